"""The paper's experiments as grids: one YAML file per table or ablation
(``configs/experiments/``), expanded into runs (:mod:`multiprox.experiments.grid`), trained,
evaluated and tabulated by ``multiprox sweep`` (:mod:`multiprox.experiments.sweep`), locally or
on a Ray cluster (:mod:`multiprox.experiments.ray_backend`). See ``docs/experiments.md``."""

from multiprox.experiments.grid import (
    Axis,
    Experiment,
    ExperimentError,
    FigureSpec,
    Run,
    expand,
    load_experiment,
)

__all__ = ["Axis", "Experiment", "ExperimentError", "FigureSpec", "Run", "expand", "load_experiment"]
