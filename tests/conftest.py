"""Suite-wide test ordering for ``python -m pytest -n 2`` (docs/benchmarks.md, "The test suite's run time").

``pyproject.toml`` runs xdist with ``--dist worksteal``: each worker gets a contiguous part of the
collected list, and a worker that runs dry takes the second half of the other's queue. Contiguous
parts keep a module's tests together, so a module-scoped fixture (a Verilator build, a Yosys run,
an exported vector folder) is made once rather than on both workers, as xdist's default ``load``
did by dealing the tests out one by one.

The tests marked ``slow`` (30 s to 2.5 min each: Verilator at 480x270, Yosys syntheses, cocotb,
the demo) are moved to the front, so one of them never starts in the last minutes of the run
while the other worker has nothing left. They use no module-scoped fixture (only ``tmp_path``
and the like), so moving them splits no module's shared setup. The order changes nothing else:
every test runs, with the same arguments.
"""


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)   # stable: the rest keep their order
