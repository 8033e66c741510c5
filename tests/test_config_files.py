"""The shipped configs live in the package (a regular install has them) and all load."""

from pathlib import Path

from multiprox.config import CONFIG_DIR, load_config
from multiprox.experiments.driver import resolve_experiment_path as _resolve_experiment_path


def test_shipped_configs_are_in_the_package_and_load():
    assert CONFIG_DIR.parent.name == "multiprox" and CONFIG_DIR.is_dir()
    files = sorted(CONFIG_DIR.glob("*.yaml")) + sorted((CONFIG_DIR / "paper").glob("*.yaml"))
    names = {f.name for f in files}
    assert {"circle_crossing.yaml", "corridor.yaml", "quickstart.yaml"} <= names
    assert len(list((CONFIG_DIR / "paper").glob("*.yaml"))) == 20
    for f in files:
        load_config(f)  # raises ConfigError on any unknown key or bad value
    # experiments are found by name, wherever the command runs
    assert Path(_resolve_experiment_path("table1")) == CONFIG_DIR / "experiments" / "table1.yaml"


def test_checkout_configs_link_points_to_the_package():
    link = Path(__file__).resolve().parents[1] / "configs"
    if link.exists():  # a source checkout
        assert link.resolve() == CONFIG_DIR.resolve()
