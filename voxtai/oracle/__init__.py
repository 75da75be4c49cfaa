"""Scripts run by a separate Python that has EvoGym installed; voxtai itself never imports EvoGym."""

from pathlib import Path

EVOGYM_BENCH = Path(__file__).with_name("evogym_bench.py")
EVOGYM_VEC_BENCH = Path(__file__).with_name("evogym_vec_bench.py")
