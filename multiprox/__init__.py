"""multiprox: socially compliant crowd navigation with proxemics-based rewards."""

import os as _os

# numba's parallel kernels (ORCA, the proxemic cost) and torch share the process. numba's default
# OpenMP threading layer leaves its pool spinning after each parallel call and slows torch's own
# OpenMP kernels down by up to 40x (measured: a softmax at 200 us becomes 8 ms right after a
# batched ORCA step; a rollout step 10x slower). The workqueue layer has no such interaction.
# An explicit NUMBA_THREADING_LAYER in the environment still wins.
if "NUMBA_THREADING_LAYER" not in _os.environ:
    import numba as _numba

    _numba.config.THREADING_LAYER = "workqueue"

__version__ = "0.1.0"
