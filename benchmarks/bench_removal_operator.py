"""Conventional 2-D dwell on a paper map: dense-BLAS kernels against sparse ones, same process.

The conventional half of notebook 12's head-to-head on one map of the paper's recipe
(seed 3, 300 mm at 1 mm, case 2's 24 mm spot, three stages, four dwell floors;
:func:`vsibf.judge.headtohead.conventional_side`) is run with
:class:`vsibf.conventional.dwell2d.RemovalOperator` multiplying its separable kernels as
dense matrices (BLAS, the default while a kernel has at most ``DENSE_KERNEL_ENTRIES``
entries) and as sparse CSR matrices (``DENSE_KERNEL_ENTRIES = 0``, the code before).
Prints both wall times (one core), their ratio and the largest relative change of a row.

    .venv/bin/python benchmarks/bench_removal_operator.py
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _compare import largest_relative_change  # noqa: E402

from vsibf.conventional import StageLimits, dwell2d  # noqa: E402
from vsibf.core import PAPER_MACHINE  # noqa: E402
from vsibf.judge import ensemble_surface  # noqa: E402
from vsibf.judge.headtohead import conventional_side  # noqa: E402
from vsibf.pipeline import PAPER_SURFACE, InlineExecutor, case_by_name, paper_cases  # noqa: E402
from vsibf.pipeline import case as f2  # noqa: E402

STAGES = [StageLimits(v, a) for v, a in ((2.0, 0.2), (20.0, 2.0), (200.0, 20.0))]
FLOORS = [0.0, 0.1, 0.2, 0.4]


def main() -> None:
    warnings.simplefilter("ignore")
    st = f2.FiguringSettings.for_machine(PAPER_MACHINE)
    spec = case_by_name("case 2", paper_cases())
    z = ensemble_surface(3, PAPER_SURFACE["corr_length_mm"])
    desired = f2.run_cases(z, [spec], st, executor=InlineExecutor(), progress=False)[0].desired
    runs = {}
    default = dwell2d.DENSE_KERNEL_ENTRIES
    for label, limit in (("sparse CSR kernels", 0), ("dense BLAS kernels", default)):
        dwell2d.DENSE_KERNEL_ENTRIES = limit
        try:
            t0 = time.perf_counter()
            rows = conventional_side(
                "seed 3", desired, spec.width_mm, st, STAGES, dwell_floors_s=FLOORS
            )
            runs[label] = (time.perf_counter() - t0, rows)
        finally:
            dwell2d.DENSE_KERNEL_ENTRIES = default
    (t_sp, rows_sp), (t_de, rows_de) = runs["sparse CSR kernels"], runs["dense BLAS kernels"]
    print("conventional side of one paper map (seed 3, 24 mm spot, 3 stages x 4 floors), 1 core")
    print(f"  sparse CSR kernels  {t_sp:7.1f} s")
    print(f"  dense BLAS kernels  {t_de:7.1f} s")
    print(f"  ratio               {t_sp / t_de:7.2f}")
    print(f"  largest relative change of a row value: {largest_relative_change(rows_de, rows_sp)}")


if __name__ == "__main__":
    main()
