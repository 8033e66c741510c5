"""World steps reproduce the recorded reference (tests/make_step_reference.py): bit for bit on the
machine and library versions that wrote it, elsewhere to a tolerance over the first steps (a
last-bit difference of another CPU's kernels grows over an episode, so only the start is
comparable)."""

import json

import make_step_reference as ref
import numpy as np
import pytest

STORED = np.load(ref.NPZ)
META = json.loads(ref.META.read_text())
EARLY_STEPS = 5


def _same_machine() -> bool:
    import make_zoo_reference

    return make_zoo_reference.provenance() == META["provenance"]


def test_the_reference_covers_every_case():
    assert sorted({k.split("/")[0] for k in STORED.files}) == sorted(ref.CASES)
    assert sorted(META["cases"]) == sorted(ref.CASES)


@pytest.mark.repro
@pytest.mark.parametrize("name", list(ref.CASES))
def test_world_steps_reproduce_the_recorded_episodes(name):
    new = ref.record(name)
    old = {k.split("/", 1)[1]: STORED[k] for k in STORED.files if k.split("/")[0] == name}
    assert sorted(new) == sorted(old)
    exact = _same_machine()
    for k, v in old.items():
        assert new[k].shape == v.shape and new[k].dtype == v.dtype, k
        if exact:
            assert np.array_equal(new[k], v, equal_nan=v.dtype.kind == "f"), k
        elif k != "reset_steps":
            n = EARLY_STEPS if v.ndim and v.shape[0] > 1 else None
            a, b = new[k][:n], v[:n]
            if v.dtype.kind == "f":
                np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5, equal_nan=True, err_msg=k)
            else:
                assert np.array_equal(a, b), k
