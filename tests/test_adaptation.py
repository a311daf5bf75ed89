"""Bounded adaptation (opt-in): with seeded measurement noise over 600 s the paper's delta
estimates grow without bound, while projection, a dead zone and sigma-modification each keep
them bounded and the tracking within the scenario's bounds. The options change nothing else."""

import numpy as np
import pytest

from asmcgen import batch, laws, pipeline
from asmcgen.errors import UserError
from asmcgen.laws.base import MEASUREMENT_FIELDS
from asmcgen.sil import step_agreement
from asmcgen.sim import SCENARIOS
from asmcgen.study import NOISE_SIGMA

from conftest import make_config

VARIANTS = {
    "plain": {},
    "projection": {
        "asmc.delta_max": [2.0, 2.0, 2.0, 2.0],
        "asmc.beta_min": [0, -1, 0, -1, 0, -1, 0, -1],
        "asmc.beta_max": [10, 1, 2, 1, 2, 1, 20, 1],
    },
    "dead zone": {"asmc.dead_zone": [0.15, 0.1, 0.1, 0.1]},
    "leakage": {"asmc.leakage": [0.01, 0.01, 0.01, 0.01]},
}
BOUND = 6.0  # every bounded variant's delta estimates stay below this over 600 s
SECONDS = 600


@pytest.fixture(scope="module")
def drift(tmp_path_factory):
    """Per variant: (delta estimates once a second, max |e| for t in [10, 600] s)."""
    work = tmp_path_factory.mktemp("drift")
    sigma = np.array([NOISE_SIGMA[f] for f in MEASUREMENT_FIELDS])
    ref = SCENARIOS["paper"].reference(0.0)
    out = {}
    for name, changes in VARIANTS.items():
        cfg = make_config(**changes)
        runner = batch.BatchRunner(batch.sources(cfg), work)
        v = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
        steps = int(SECONDS / cfg.sample_time)
        xs, _, est = runner.trajectory(
            steps,
            v,
            np.tile([1.0, 1.0, 0.0], (4, 1)),
            ref,
            8,
            sigma=sigma,
            seed=11,
            every=1000,
            n_estimates=12,
        )
        e = np.abs(ref[:4] - xs[:, [0, 2, 4, 6]])[10:]  # t >= 10 s
        out[name] = (est[:, 8:], e.max(axis=0))
    return out


def test_plain_delta_estimates_grow_without_bound_under_noise(drift):
    delta, _ = drift["plain"]
    assert np.all(delta[-1] > BOUND)
    assert np.all(delta[600] > 4 * delta[100])  # about linear: lambda E|s| > 0
    assert np.all(np.diff(delta, axis=0) >= 0)  # and it never decreases


@pytest.mark.parametrize("variant", ["projection", "dead zone", "leakage"])
def test_each_bounded_variant_stays_bounded_and_tracks(drift, variant):
    delta, err = drift[variant]
    assert np.all(delta <= BOUND), delta.max(axis=0)
    assert np.all(err <= np.asarray(SCENARIOS["paper"].bounds)), err
    if variant == "leakage":  # converging, not creeping
        assert np.all(delta[600] - delta[300] < 0.1 * (delta[300] - delta[0]))


@pytest.mark.parametrize("variant", ["projection", "dead zone", "leakage"])
def test_bounded_variants_agree_with_their_reference(tmp_path, variant):
    cfg = make_config(**VARIANTS[variant])
    program, c = pipeline.c_controller(cfg, tmp_path)
    a = step_agreement(program, c, n=3000, seed=5)
    assert a.passed, a


def test_without_options_the_updates_are_the_papers():
    plain = pipeline.generate(make_config())[1]["asmc.c"]
    for word in ("dead_zone", "sigma1", "_max = ", "adapting"):
        assert word not in plain


@pytest.mark.parametrize(
    "changes,needle",
    [
        ({"asmc.beta_min": [0] * 8}, "asmc.beta_max: missing"),
        ({"asmc.beta_min": [0] * 8, "asmc.beta_max": [1, 1, 1, 0, 1, 1, 1, 1]}, "asmc.beta_max[3]"),
    ],
)
def test_inconsistent_projection_bounds_are_refused(changes, needle):
    with pytest.raises(UserError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        laws.build(make_config(**changes))


def test_projection_bounds_are_named_as_the_papers_betas_and_deltas():
    """README: projection of beta1..beta8 onto [beta_min, beta_max] and of delta1..delta4 onto
    [0, delta_max]; the generated bound `betaN_min` is beta_min[N - 1] of the file."""
    changes = VARIANTS["projection"]
    values = {c.name: c.value for c in laws.build(make_config(**changes)).constants}
    for n in range(1, 9):
        assert values[f"beta{n}_min"] == changes["asmc.beta_min"][n - 1], n
        assert values[f"beta{n}_max"] == changes["asmc.beta_max"][n - 1], n
    for n in range(1, 5):
        assert values[f"delta{n}_max"] == changes["asmc.delta_max"][n - 1], n
    assert "beta0_min" not in values and "beta9_min" not in values
