"""The cell picture's face array: ragged faces (mesh triangles + grid discs) reach matplotlib padded and masked."""
import numpy as np
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from results.cell_figure import _padded


def _ragged(seed=0):
    rng = np.random.default_rng(seed)
    # away from the origin, so padding with zeros (or leftover memory) would move the data limits
    return [rng.uniform(5.0, 6.0, (m, 3)) for m in (3, 10, 3, 4, 10, 3)]


def test_padding_repeats_the_first_vertex_and_is_masked():
    faces = _ragged()
    a = _padded(faces)
    assert a.shape == (6, 10, 3)
    for i, f in enumerate(faces):
        np.testing.assert_array_equal(a.data[i, :len(f)], f)
        np.testing.assert_array_equal(a.data[i, len(f):], np.broadcast_to(f[0], (10 - len(f), 3)))
        assert not a.mask[i, :len(f)].any() and a.mask[i, len(f):].all()


def test_axis_limits_are_the_faces_box():
    faces = _ragged(1)
    allv = np.concatenate(faces)
    ax = Figure().add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(_padded(faces)))
    np.testing.assert_allclose(ax.xy_dataLim.get_points(), [allv.min(0)[:2], allv.max(0)[:2]])
    np.testing.assert_allclose(ax.zz_dataLim.get_points()[:, 0], [allv[:, 2].min(), allv[:, 2].max()])


def test_cli_help_renders_nothing_and_bad_input_is_one_line(tmp_path, monkeypatch, capsys):
    from results.cell_figure import main
    monkeypatch.chdir(tmp_path)
    assert main(["--help"]) == 0
    assert "cell=panda" in capsys.readouterr().out and not list(tmp_path.iterdir())  # no '--help.png'
    assert main(["--colour"]) == 2 and main(["cell=no_such_cell"]) == 2
    err = [l for l in capsys.readouterr().err.splitlines() if l]
    assert len(err) == 2 and all(l.startswith("error:") for l in err) and "no_such_cell" in err[1]


def test_cli_draws_any_cell(tmp_path):
    from results.cell_figure import main
    out = tmp_path / "panda.png"
    assert main(["--out", str(out), "cell=panda", "cell.acm.samples=200"]) == 0
    assert out.stat().st_size > 50_000
