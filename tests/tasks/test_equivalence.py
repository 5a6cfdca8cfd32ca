"""benchmarks/equivalence.py's comparison: every deterministic column compared, timing columns skipped, row order
by the attempt's keys (shards arrive in any order)."""

import importlib.util
from pathlib import Path

import pyarrow as pa

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("equivalence", ROOT / "benchmarks" / "equivalence.py")
eq = importlib.util.module_from_spec(spec)
spec.loader.exec_module(eq)


def table(**cols):
    return pa.table(cols)


def test_timing_columns_are_skipped_and_rows_matched_by_key():
    a = table(grasp_id=[0, 1], outcome=["success", "no_ik"], planning_time=[0.1, 0.2], path_length=[1.5, float("nan")])
    b = table(grasp_id=[1, 0], outcome=["no_ik", "success"], planning_time=[0.9, 0.3], path_length=[float("nan"), 1.5])
    verdict = eq.compare_tables(a, b, eq.SORT_KEYS)
    assert verdict.startswith("IDENTICAL (2 rows x 3 columns") and "planning_time" in verdict


def test_a_changed_deterministic_value_is_reported_with_its_column():
    a = table(grasp_id=[0, 1], n_checks=[10, 20], attempt_time=[1.0, 2.0])
    b = table(grasp_id=[0, 1], n_checks=[10, 21], attempt_time=[1.0, 2.0])
    assert eq.compare_tables(a, b, eq.SORT_KEYS) == "DIFFERENT in 1 columns (rows differing: {'n_checks': 1})"
    c = table(grasp_id=[0, 1], n_checks=[10, 20], seed=[1, 2])
    assert eq.compare_tables(a, c, eq.SORT_KEYS).startswith("DIFFERENT columns")


def test_an_attempt_that_reached_the_time_limit_is_listed_apart():
    keys = dict(planner=["P", "P"], objective=["o", "o"], region=["r", "r"], rep=[0, 0], grasp_id=[0, 1])
    a = table(**keys, outcome=["success", "not_found"], planning_time=[0.5, 2.01], n_checks=[5, 9])
    b = table(**keys, outcome=["success", "success"], planning_time=[0.5, 1.2], n_checks=[5, 7])
    verdict, bound = eq.compare_shards(a, b, 2.0)
    assert verdict.startswith("IDENTICAL but for 1 of 2 attempts") and bound == {("P", "o", "r", 0, 1)}
    c = table(**keys, outcome=["success", "not_found"], planning_time=[0.5, 1.9], n_checks=[5, 9])
    verdict, _ = eq.compare_shards(c, b, 2.0)  # well within the limit on both sides: a real difference
    assert verdict.startswith("DIFFERENT") and "1 of them not budget-bound" in verdict
