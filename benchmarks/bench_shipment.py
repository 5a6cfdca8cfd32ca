"""What shipping the cell to the workers costs (tasks/shipment.py), for the thesis cell, in CPU time: the driver's
collection, a task's deserialisation of the shipment (Ray hands every task the object), a node's install (cold
and with its copies in place) and a worker's build of the cell from the copies (no ACM sampling).

    python benchmarks/bench_shipment.py          # output: benchmarks/results/bench_shipment.txt
"""

from __future__ import annotations

import os
import pickle
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from binpick_core.cell.build import build_cell  # noqa: E402
from tasks.shipment import Shipment  # noqa: E402


def cpu_ms(f, n=1):
    ts = []
    for _ in range(n):
        t = time.process_time()
        f()
        ts.append(time.process_time() - t)
    return 1e3 * sorted(ts)[len(ts) // 2]


def main():
    cell = build_cell()
    shipment = Shipment.collect(cell)
    blob = pickle.dumps(shipment, protocol=5)
    node = tempfile.mkdtemp()
    lines = [f"cell {cell.spec.name} ({cell.hash}): {len(shipment.blobs)} files, {shipment.nbytes / 1e6:.2f} MB; "
             f"cache files {sorted(shipment.cache)}",
             f"collect on the driver      {cpu_ms(lambda: Shipment.collect(cell), 5):7.1f} ms CPU (median of 5)",
             f"deserialise (per task)     {cpu_ms(lambda: pickle.loads(blob), 21):7.1f} ms CPU (median of 21)",
             f"install on a fresh node    {cpu_ms(lambda: shipment.install(node)):7.1f} ms CPU",
             f"install, copies in place   {cpu_ms(lambda: shipment.install(node), 5):7.1f} ms CPU (median of 5)",
             f"build the cell from them   {cpu_ms(lambda: shipment.build_cell(node), 3):7.1f} ms CPU (median of 3)"]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "bench_shipment.txt")
    with open(out, "w") as f:
        f.write(text)


if __name__ == "__main__":
    main()
