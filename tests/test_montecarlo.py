"""The batch closed loop in C against the Python reference, and Monte Carlo campaigns: their
files, their reproducibility whatever the workers, and their records re-simulated."""

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from asmcgen import batch, laws, montecarlo
from asmcgen import config as cfgmod
from asmcgen.config import Vehicle
from asmcgen.errors import UserError
from asmcgen.laws.base import ReferenceController
from asmcgen.plants import PLANTS
from asmcgen.reference import Generator
from asmcgen.sim import SCENARIOS, Scenario, make_plant, scenario_from, simulate

from conftest import DEFAULT_TOML, make_config, run_cli

REF = SCENARIOS["paper"].reference(0.0)


def _scenario(dist, duration, plant):
    """The paper scenario with d_i = A_i sin(w_i t + p_i) on the plant's channels."""

    def disturbance(t):
        d = [A * ca.sin(w * t + p) for A, w, p in dist]
        return ([0, 0] + d) if plant == "paper" else d

    base = SCENARIOS["paper"]
    return Scenario("mc", duration, base.reference, disturbance, base.window, base.bounds)


def _reference_run(cfg, vehicle_row, dist, duration, plant="paper"):
    cfg = dataclasses.replace(cfg, vehicle=Vehicle(*vehicle_row))
    sc = _scenario(dist, duration, plant)
    program = laws.build(cfg)
    return simulate(
        ReferenceController(program),
        make_plant(cfg, sc, plant),
        sc,
        cfg.sample_time,
        program.state_names(),
    )


@pytest.fixture(scope="module")
def runners(tmp_path_factory):
    cfg = make_config()
    work = tmp_path_factory.mktemp("batch")
    return cfg, {k: batch.BatchRunner(batch.sources(cfg, k), work) for k in PLANTS}


@pytest.mark.parametrize("plant", PLANTS.names())
def test_batch_loop_reproduces_the_python_reference(runners, plant):
    cfg, r = runners
    rng = np.random.default_rng(4)
    nominal = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
    nd = len(PLANTS[plant].disturbances)
    cases = [(nominal, np.tile([1.0, 1.0, 0.0], (nd, 1)))]  # the paper's sin(t)
    perturbed = nominal.copy()
    perturbed[:10] *= rng.uniform(0.6, 1.4, 10)
    perturbed[1] = nominal[1]  # g stays
    cases.append(
        (
            perturbed,
            np.column_stack(
                [rng.uniform(0, 2, nd), rng.uniform(0.5, 2, nd), rng.uniform(0, 6.28, nd)]
            ),
        )
    )
    steps = 20000 if plant == "paper" else 5000
    for v, d in cases:
        tr = _reference_run(cfg, v, d, steps * cfg.sample_time, plant)
        xs, us, _ = r[plant].trajectory(steps, v, d, REF, len(tr.plant_states))
        assert np.abs(xs - tr.x).max() <= 1e-9
        assert np.abs(us - tr.u).max() <= 1e-9 * np.abs(tr.u).max()
        assert np.abs(xs[-1] - xs[0]).max() > 1  # it flew


def test_batch_figures_are_those_of_its_trajectory(runners):
    cfg, r = runners
    vehicles, dist = montecarlo.sample(cfg, montecarlo.Campaign(5, 3.0, seed=2))
    steps, w0 = 3000, 1000
    out = r["paper"].run(steps, w0, vehicles, dist, REF, np.array(montecarlo.DIVERGENCE))
    for k in range(5):
        xs, us, _ = r["paper"].trajectory(steps, vehicles[k], dist[k], REF, 8)
        e = REF[:4] - xs[:, [0, 2, 4, 6]]
        row = dict(zip(batch.OUT_FIELDS, out[k]))
        np.testing.assert_allclose(
            [row[f"iae_{a}"] for a in ("z", "phi", "theta", "psi")],
            cfg.sample_time * np.abs(e).sum(axis=0),
            rtol=1e-12,
        )
        np.testing.assert_allclose(
            [row[f"max_e_{a}"] for a in ("z", "phi", "theta", "psi")],
            np.abs(e[w0:]).max(axis=0),
            rtol=1e-15,
        )
        np.testing.assert_allclose(
            [row[f"max_U{i}"] for i in range(1, 5)], np.abs(us).max(axis=0), rtol=1e-15
        )
        np.testing.assert_array_equal(
            [row[f"final_e_{a}"] for a in ("z", "phi", "theta", "psi")], e[-1]
        )
        assert row["diverged"] == 0 and row["steps_flown"] == steps
    # Hovering where it starts, undisturbed, the drone needs no torque: every max |U| is that of
    # the flight, from nothing, not from some starting value of the loop's own.
    still, hover = np.zeros_like(dist[:1]), np.zeros_like(REF)
    out = r["paper"].run(200, 0, vehicles[:1], still, hover, np.array(montecarlo.DIVERGENCE))
    _, us, _ = r["paper"].trajectory(200, vehicles[0], still[0], hover, 8)
    row = dict(zip(batch.OUT_FIELDS, out[0]))
    assert np.abs(us[:, 1:]).max() < 1e-9
    np.testing.assert_allclose(
        [row[f"max_U{i}"] for i in range(1, 5)], np.abs(us).max(axis=0), rtol=1e-15, atol=1e-300
    )


def _gaussians(seed, n):
    """n standard Gaussians: splitmix64 (Steele, Lea and Flood 2014) from `seed`, two of its
    doubles in (0, 1) per Box-Muller draw, the first for the radius and the second the angle."""
    mask, state, out = 2**64 - 1, seed, []
    for _ in range(n):
        u = []
        for _ in range(2):
            state = (state + 0x9E3779B97F4A7C15) & mask
            z = ((state ^ (state >> 30)) * 0xBF58476D1CE4E5B9) & mask
            z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
            u.append(((z ^ (z >> 31)) >> 11) * 2.0**-53 + 2.0**-54)
        out.append(math.sqrt(-2.0 * math.log(u[0])) * math.cos(2 * math.pi * u[1]))
    return np.array(out)


def test_the_noise_stream_is_splitmix64_through_box_muller_exactly(runners):
    """The runner's Gaussians are those of splitmix64 and Box-Muller to the last bit (the same
    libm's log, cos and sqrt), from any 64-bit seed, and standard: mean 0, deviation 1, 68.3 %
    within one deviation and 95.4 % within two."""
    _, r = runners
    for seed in (0, 11, 2**63 + 5, 2**64 - 1):
        np.testing.assert_array_equal(r["paper"].noise(seed, 500), _gaussians(seed, 500))
    g = r["paper"].noise(3, 200_000)
    assert abs(g.mean()) < 0.01 and abs(g.std() - 1) < 0.01
    assert abs(np.mean(np.abs(g) < 1) - 0.6827) < 0.005
    assert abs(np.mean(np.abs(g) < 2) - 0.9545) < 0.003


def test_noisy_runs_read_the_documented_seeded_gaussian_noise(runners):
    """With `sigma` the controller reads y + sigma_i n_i, n_i standard Gaussians drawn 8 per
    sample in the order of the measurement fields, run r of a block from the stream
    seed + r 0x9E3779B97F4A7C15, and the figures are of the true plant: the Python loop fed
    the same noise flies the same flight."""
    cfg, r = runners
    steps, seed = 600, 11
    sigma = np.array([0.01, 0.005, 0.005, 0.005, 0.05, 0.02, 0.02, 0.02])
    v = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
    d = np.tile([1.0, 1.0, 0.0], (4, 1))
    bounds = np.array(montecarlo.DIVERGENCE)
    out = r["paper"].run(
        steps, 100, np.tile(v, (2, 1)), np.tile(d, (2, 1, 1)), REF, bounds, sigma, seed
    )
    program = laws.build(cfg)
    sc = _scenario(d, steps * cfg.sample_time, "paper")
    quiet = simulate(ReferenceController(program), make_plant(cfg, sc), sc, cfg.sample_time, ())
    for run in range(2):
        stream = (seed + run * 0x9E3779B97F4A7C15) % 2**64
        noise = _gaussians(stream, (steps + 1) * 8).reshape(steps + 1, 8) * sigma
        tr = simulate(
            ReferenceController(program),
            make_plant(cfg, sc),
            sc,
            cfg.sample_time,
            program.state_names(),
            noise=noise,
        )
        assert np.abs(tr.x - quiet.x).max() > 1e-4  # the noise moved the flight
        e = tr.ref[:, :4] - tr.y[:, :4]
        row = dict(zip(batch.OUT_FIELDS, out[run]))
        axes = ("z", "phi", "theta", "psi")
        np.testing.assert_allclose([row[f"final_e_{a}"] for a in axes], e[-1], rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            [row[f"max_e_{a}"] for a in axes], np.abs(e[100:]).max(axis=0), rtol=0, atol=1e-9
        )
        np.testing.assert_allclose(
            [row[f"iae_{a}"] for a in axes],
            cfg.sample_time * np.abs(e).sum(axis=0),
            rtol=0,
            atol=1e-9,
        )
        if run == 0:
            xs, us, _ = r["paper"].trajectory(steps, v, d, REF, 8, sigma=sigma, seed=seed)
            assert np.abs(xs - tr.x).max() <= 1e-9
            assert np.abs(us - tr.u).max() <= 1e-9 * np.abs(tr.u).max()


def test_a_climb_from_rest_leaves_the_attitude_exactly_level(runners):
    """The runs start at rest at the origin. Climbing straight up to 8 m without disturbance
    asks no torque: the attitude, its rates and its errors stay exactly zero in both loops
    while the height moves. A run diverges where an error goes beyond its bound, not where
    it reaches it."""
    cfg, r = runners
    v = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
    still = np.zeros((4, 3))
    climb = np.array([8.0] + [0.0] * 11)
    xs, us, _ = r["paper"].trajectory(500, v, still, climb, 8)
    np.testing.assert_array_equal(xs[0], np.zeros(8))
    assert np.abs(xs[-1, 0]) > 0.01 and np.abs(xs[-1, 1]) > 0.1  # z and dz moved
    assert np.all(xs[:, 2:] == 0) and np.all(us[:, 1:] == 0)
    out = r["paper"].run(500, 0, v[None], still[None], climb, np.array(montecarlo.DIVERGENCE))
    row = dict(zip(batch.OUT_FIELDS, out[0]))
    assert row["iae_z"] > 0 and row["max_e_z"] == 8.0 and row["steps_flown"] == 500
    for a in ("phi", "theta", "psi"):
        assert row[f"iae_{a}"] == 0 and row[f"max_e_{a}"] == 0 and row[f"final_e_{a}"] == 0
    assert row["max_U2"] == row["max_U3"] == row["max_U4"] == 0
    # a bound reached exactly is not beyond: held to max |e| itself the run flies on
    exact = np.array([8.0, 0.0, 0.0, 0.0])
    out = r["paper"].run(500, 0, v[None], still[None], climb, exact)
    assert out[0, 16] == 0 and out[0, 17] == 500
    for i in range(4):
        below = exact.copy()
        below[i] = -1e-300 if i else np.nextafter(8.0, 0.0)
        out = r["paper"].run(500, 0, v[None], still[None], climb, below)
        assert out[0, 16] == 1 and out[0, 17] == 0, i  # beyond it at the first sample


def test_a_run_of_no_samples_has_no_final_error(runners):
    """Asked for fewer than one sample, a run flies none: nothing accumulated, no final error
    (NaN, not a zero that would read as perfect tracking); a run of one sample has the errors
    of the start, at rest at the origin."""
    cfg, r = runners
    v = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
    still, bounds = np.zeros((1, 4, 3)), np.array(montecarlo.DIVERGENCE)
    row = dict(zip(batch.OUT_FIELDS, r["paper"].run(-1, 0, v[None], still, REF, bounds)[0]))
    axes = ("z", "phi", "theta", "psi")
    assert all(math.isnan(row[f"final_e_{a}"]) for a in axes), row
    assert all(row[f"iae_{a}"] == 0 and row[f"max_e_{a}"] == 0 for a in axes), row
    assert row["diverged"] == 0 and row["steps_flown"] == 0
    row = dict(zip(batch.OUT_FIELDS, r["paper"].run(0, 0, v[None], still, REF, bounds)[0]))
    assert [row[f"final_e_{a}"] for a in axes] == list(REF[:4])


def test_noise_without_a_seed_is_the_stream_of_seed_0_and_no_estimates_are_recorded(runners):
    """Unless told, a noisy run draws from seed 0 (run r of a block from r 0x9E3779B97F4A7C15),
    a trajectory records every sample and none of the controller's estimates."""
    cfg, r = runners
    vehicles, dist = montecarlo.sample(cfg, montecarlo.Campaign(2, 1.0, seed=3))
    sigma, bounds = np.full(8, 1e-3), np.array(montecarlo.DIVERGENCE)
    out = r["paper"].run(300, 0, vehicles, dist, REF, bounds, sigma)
    np.testing.assert_array_equal(
        out, r["paper"].run(300, 0, vehicles, dist, REF, bounds, sigma, 0)
    )
    assert not np.array_equal(out, r["paper"].run(300, 0, vehicles, dist, REF, bounds, sigma, 1))
    xs, us, est = r["paper"].trajectory(300, vehicles[0], dist[0], REF, 8, sigma)
    again = r["paper"].trajectory(300, vehicles[0], dist[0], REF, 8, sigma, seed=0, every=1)
    for a, b in zip((xs, us), again):
        np.testing.assert_array_equal(a, b)
    assert xs.shape == (301, 8) and us.shape == (301, 4) and est.shape == (301, 0)
    other = r["paper"].trajectory(300, vehicles[0], dist[0], REF, 8, sigma, seed=1)[0]
    assert not np.array_equal(xs, other)
    _, _, est = r["paper"].trajectory(300, vehicles[0], dist[0], REF, 8, n_estimates=3, every=100)
    assert est.shape == (4, 3) and np.all(est[0] == 0) and np.all(est[1:] != 0)


def test_the_runner_writes_its_outputs_and_nothing_beyond(runners):
    """Each function of the runner fills the rows it is asked for and not one element more: a
    sentinel past the end of every output buffer is left as it was (numpy would not see a C
    write beyond), whatever lies beyond its inputs."""
    cfg, r = runners
    run, name, mark = r["paper"], cfg.name, -12345.5
    lib, ffi = run.lib, run.ffi

    def ptr(a):
        return ffi.cast("double *", a.ctypes.data)

    vehicles, dist = montecarlo.sample(cfg, montecarlo.Campaign(3, 1.0, seed=6))
    bounds, sigma = np.array(montecarlo.DIVERGENCE), np.full(8, 1e-3)
    gen = _wavy(cfg).reference
    g = batch.reference_parameters(gen)
    for noise in (None, sigma):
        out = np.full((3, len(batch.OUT_FIELDS)), mark)
        fn = getattr(lib, f"{name}_batch")
        fn(
            2,
            200,
            0,
            ptr(vehicles),
            ptr(dist),
            ptr(g),
            ptr(bounds),
            ptr(out),
            ffi.NULL if noise is None else ptr(noise),
            4,
        )
        assert np.all(out[2] == mark), out[2]
        np.testing.assert_array_equal(
            out[:2], run.run(200, 0, vehicles[:2], dist[:2], gen, bounds, noise, 4)
        )
    xs, us, est = np.full((6, 8), mark), np.full((6, 4), mark), np.full((6, 3), mark)
    getattr(lib, f"{name}_trajectory")(
        200,
        50,
        ptr(vehicles[0]),
        ptr(dist[0]),
        ptr(g),
        ptr(sigma),
        4,
        3,
        ptr(xs),
        ptr(us),
        ptr(est),
    )
    assert np.all(xs[5] == mark) and np.all(us[5] == mark) and np.all(est[5] == mark)
    want = run.trajectory(200, vehicles[0], dist[0], gen, 8, sigma, 4, every=50, n_estimates=3)
    for a, b in zip((xs[:5], us[:5], est[:5]), want):
        np.testing.assert_array_equal(a, b)
    noise = np.full(11, mark)
    getattr(lib, f"{name}_noise")(4, 10, ptr(noise))
    assert noise[10] == mark and np.array_equal(noise[:10], run.noise(4, 10))
    for t in (0.0, 1.0, 2.0, 2.5, 3.5):
        ref = np.full(13, mark)
        getattr(lib, f"{name}_batch_reference")(ptr(g), t, ptr(ref))
        assert ref[12] == mark and np.array_equal(ref[:12], gen(t)), t


def test_plant_substeps_converge_to_the_same_flight(runners, tmp_path):
    """RK4 substeps refine the plant's integration: 1 and 4 substeps agree to RK4's accuracy,
    and 4 and 8 agree better still."""
    cfg, _ = runners
    v = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
    d = np.tile([1.0, 1.0, 0.0], (4, 1))
    xs = {
        n: batch.BatchRunner(batch.sources(cfg, "paper", n), tmp_path).trajectory(
            5000, v, d, REF, 8
        )[0]
        for n in (1, 4, 8)
    }
    coarse, fine = np.abs(xs[1] - xs[8]).max(), np.abs(xs[4] - xs[8]).max()
    assert 0 < fine < coarse < 1e-6


def test_a_diverging_run_is_flagged_and_stopped(runners, tmp_path):
    cfg = make_config(sample_time=0.005, strict=False)  # the paper's k1 at 200 Hz diverges
    r = batch.BatchRunner(batch.sources(cfg), tmp_path)
    v = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
    out = r.run(
        4000,
        2000,
        v[None],
        np.tile([1.0, 1.0, 0.0], (1, 4, 1)),
        REF,
        np.array(montecarlo.DIVERGENCE),
    )
    row = dict(zip(batch.OUT_FIELDS, out[0]))
    assert row["diverged"] == 1 and row["steps_flown"] < 4000


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("mc") / "results.npz"
    # The shortest campaign with a judged window: success is judged over t >= 10 s.
    proc = run_cli(
        "montecarlo", "--runs", 250, "--duration", 10.5, "--seed", 9, "--out", out, "--workers", 2
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out, proc


def test_campaign_writes_results_summary_and_figures(campaign):
    out, proc = campaign
    data = np.load(out)
    assert data["vehicles"].shape == (250, len(batch.VEHICLE_FIELDS))
    assert data["disturbances"].shape == (250, 4, 3)
    for k in ("iae", "final_error", "max_error", "max_U"):
        assert data[k].shape == (250, 4) and np.all(np.isfinite(data[k]))
    assert data["diverged"].shape == (250,) and int(data["seed"]) == 9
    spread = data["vehicles"][:, 0] / make_config().vehicle.m
    assert 0.5 <= spread.min() < 0.6 and 1.4 < spread.max() <= 1.5  # +-50 % of m
    assert "steps/s" in proc.stdout and "success" in proc.stdout
    for name in ("mc_success.png", "mc_iae.png", "mc_worst.png"):
        assert (out.with_suffix("") / name).stat().st_size > 10_000


def test_results_do_not_depend_on_the_number_of_workers(campaign):
    out, _ = campaign
    cfg = laws.load_config()
    one = montecarlo.run(cfg, montecarlo.Campaign(250, 10.5, seed=9), workers=1)
    data = np.load(out)
    np.testing.assert_array_equal(one.block("iae"), data["iae"])
    np.testing.assert_array_equal(one.vehicles, data["vehicles"])


def test_recorded_runs_resimulate_with_the_reference(campaign):
    out, _ = campaign
    data = np.load(out)
    cfg = laws.load_config()
    worst = int(np.argmax(data["iae"].sum(axis=1)))
    for k in (0, 117, worst):
        tr = _reference_run(
            cfg, data["vehicles"][k], data["disturbances"][k], float(data["duration"])
        )
        e = tr.tracking_error()
        np.testing.assert_allclose(
            data["iae"][k], cfg.sample_time * np.abs(e).sum(axis=0), rtol=1e-9
        )
        np.testing.assert_allclose(data["final_error"][k], e[-1], rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(data["max_U"][k], np.abs(tr.u).max(axis=0), rtol=1e-9)


def test_a_dask_cluster_gives_the_local_results(campaign):
    distributed = pytest.importorskip("distributed")
    out, _ = campaign
    cfg = laws.load_config()
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None, processes=True
    ) as cluster:
        r = montecarlo.run(
            cfg, montecarlo.Campaign(250, 10.5, seed=9), scheduler=cluster.scheduler_address
        )
    data = np.load(out)
    np.testing.assert_array_equal(r.block("iae"), data["iae"])
    np.testing.assert_array_equal(r.diverged, data["diverged"])


def test_bad_campaign_arguments_are_refused(tmp_path):
    for args, needle in (
        (["--spread", "1.5"], "--spread"),
        (["--duration", "-1"], "--duration"),
        (["--out", tmp_path / "no" / "r.npz"], "no folder"),
        (["--scheduler", "tcp://127.0.0.1:1"], "Dask scheduler"),
        (["--perturb", "m,mass"], "'mass' is not a perturbable parameter"),
        # the figures folder is replaced whole: a results file inside it would go with it
        (["--out", tmp_path / "res" / "r.npz", "--plots", tmp_path / "res"], "inside the figures"),
    ):
        (tmp_path / "res").mkdir(exist_ok=True)
        proc = run_cli("montecarlo", "--runs", 10, "--duration", 11, *args)
        assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
        assert list((tmp_path / "res").iterdir()) == []  # refused before the campaign


def test_a_campaign_perturbs_only_the_parameters_it_names():
    """`--perturb mass-inertia` (issue 12's fleet campaign): m, Jx, Jy, Jz each drawn within
    +-spread of the nominal, every other vehicle field exactly nominal."""
    cfg = make_config()
    names = montecarlo.parse_perturb("mass-inertia")
    assert names == montecarlo.parse_perturb("Jz,Jy,Jx,m") == ("m", "Jx", "Jy", "Jz")
    vehicles, _ = montecarlo.sample(
        cfg, montecarlo.Campaign(400, 1.0, seed=3, spread=0.3, perturbed=names)
    )
    for j, field in enumerate(batch.VEHICLE_FIELDS):
        nominal = getattr(cfg.vehicle, field)
        if field in ("m", "Jx", "Jy", "Jz"):
            ratio = vehicles[:, j] / nominal
            assert 0.7 <= ratio.min() < 0.72 and 1.28 < ratio.max() <= 1.3, field
        else:  # thrust_max included, infinite here
            assert np.all(vehicles[:, j] == nominal), field
    assert montecarlo.parse_perturb("all") == montecarlo.PERTURBED
    with pytest.raises(UserError, match="named twice"):
        montecarlo.parse_perturb("m,m")


def test_batch_inputs_of_any_layout_and_type_give_the_same_results(runners):
    """The runner hands raw pointers to C: strided views, Fortran order, float32 and lists must
    read the same numbers as contiguous float64 (every value below is exact in float32)."""
    cfg, r = runners
    vehicles, dist = montecarlo.sample(cfg, montecarlo.Campaign(3, 1.0, seed=5))
    bounds = np.array(montecarlo.DIVERGENCE)
    assert np.array_equal(bounds.astype(np.float32), bounds)
    expected = r["paper"].run(500, 100, vehicles, dist, REF, bounds)
    wide = np.zeros((vehicles.shape[0], 2 * vehicles.shape[1]))
    wide[:, ::2] = vehicles  # a strided view
    ref_wide = np.zeros(2 * len(REF))
    ref_wide[::2] = REF
    got = r["paper"].run(
        500, 100, wide[:, ::2], np.asfortranarray(dist), ref_wide[::2], bounds.astype(np.float32)
    )
    np.testing.assert_array_equal(got, expected)
    got = r["paper"].run(500, 100, vehicles.tolist(), dist, list(REF), list(bounds))
    np.testing.assert_array_equal(got, expected)
    sigma = np.full(8, 0.01)
    want = r["paper"].trajectory(500, vehicles[0], dist[0], REF, 8, sigma=sigma, seed=3)
    sig_wide = np.zeros(16)
    sig_wide[::2] = sigma
    got = r["paper"].trajectory(
        500, wide[0, ::2], np.asfortranarray(dist[0]), ref_wide[::2], 8, sigma=sig_wide[::2], seed=3
    )
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)


def test_the_runner_takes_one_rk4_step_per_sample_by_default():
    """One substep unless told otherwise (`montecarlo --substeps`'s default)."""
    cfg = make_config()
    assert batch.runner_source(cfg) == batch.runner_source(cfg, "paper", 1)
    assert batch.sources(cfg).key() == batch.sources(cfg, "paper", 1).key()


def test_the_runner_source_ends_with_a_newline():
    """C99 (5.1.1.2) requires a non-empty source file to end in a new-line character."""
    assert batch.runner_source(make_config()).endswith("}\n")


def test_a_runner_that_does_not_compile_says_why_in_words(tmp_path):
    src = batch.Sources("broken", {"broken_batch.c": "int broken(void) { return }\n"})
    from asmcgen.errors import ToolError

    with pytest.raises(
        ToolError, match=r"gcc exited with status 1 \(compiling the batch runner\)"
    ) as e:
        batch.BatchRunner(src, tmp_path)
    assert "error: expected expression" in str(e.value)
    assert "b'" not in str(e.value) and "\\n" not in str(e.value)


# A scenario with every part of the reference generator: steps, ramps, sinusoids, waypoints.
WAVY = {
    "name": "wavy",
    "duration": 4.0,
    "step": [1.0, 0.05, 0.0, 0.1],
    "ramp": [0.1, 0.0, 0.01, 0.0],
    "amplitude": [0.3, 0.05, 0.1, 0.0],
    "frequency": [1.5, 2.0, 0.7, 0.0],
    "waypoints": [[0.5, 0, 0, 0, 0], [2.0, 1.0, 0.1, -0.1, 0.2], [3.0, 0.5, 0.0, 0.0, 0.0]],
    "disturbance": [0, 0, 0.5, 0.3, 0.3, 0.2],
}


def _written_reference(t):
    """x_d, dx_d, ddx_d of WAVY at t, written out: step + ramp t + A sin(w t), plus the quintic
    10 s^3 - 15 s^4 + 6 s^5 between waypoints (held outside them)."""
    out = np.zeros(12)
    rows = WAVY["waypoints"]
    for i in range(4):
        a, w = WAVY["amplitude"][i], WAVY["frequency"][i]
        x = WAVY["step"][i] + WAVY["ramp"][i] * t + a * math.sin(w * t)
        dx = WAVY["ramp"][i] + a * w * math.cos(w * t)
        ddx = -a * w * w * math.sin(w * t)
        if t <= rows[0][0]:
            x += rows[0][1 + i]
        elif t >= rows[-1][0]:
            x += rows[-1][1 + i]
        else:
            j = max(j for j in range(len(rows)) if rows[j][0] <= t)
            (t0, *p0), (t1, *p1) = rows[j], rows[j + 1]
            T, d = t1 - t0, p1[i] - p0[i]
            s = (t - t0) / T
            x += p0[i] + d * (10 * s**3 - 15 * s**4 + 6 * s**5)
            dx += d * (30 * s**2 - 60 * s**3 + 30 * s**4) / T
            ddx += d * (60 * s - 180 * s**2 + 120 * s**3) / T**2
        out[i], out[4 + i], out[8 + i] = x, dx, ddx
    return out


def _wavy(cfg):
    return scenario_from(cfgmod.parse_scenario(WAVY, "<test>"))


def _assert_same_bits(a, b):
    """The same doubles bit for bit: equal values, and zeros of the same sign."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(np.signbit(a), np.signbit(b))


def test_the_batch_reference_is_the_scenarios_sample_by_sample(runners):
    cfg, r = runners
    sc = _wavy(cfg)
    t = np.arange(int(round(sc.duration / cfg.sample_time)) + 1) * cfg.sample_time
    c = r["paper"].reference(sc.reference, t)
    np.testing.assert_allclose(c, [_written_reference(tk) for tk in t], rtol=0, atol=1e-12)
    # the same operations in the same order as the Python generator: the same numbers, to the
    # sign of a zero
    _assert_same_bits(c, [sc.reference(tk) for tk in t])


def test_a_waypoint_time_gives_the_waypoint_exactly(runners):
    """At a sample time that is a waypoint's time the reference is that waypoint, exactly, at
    rest (zero speed and acceleration), in C as in Python: the move towards it has ended there
    (the blend's end value w_j + (w_{j+1} - w_j) is not w_{j+1} in floating point for these
    values) and the next one has not begun."""
    cfg, r = runners
    ts = cfg.sample_time
    times = [k * ts for k in (300, 700, 1100)]  # the runner's sample times k TS
    values = [(0.7, 0.2, 1.1, -0.7), (0.1, 0.05, 0.3, -0.1), (-0.3, 0.05, 0.9, 0.2)]
    gen = Generator(waypoints=tuple((t, *v) for t, v in zip(times, values)))
    for a, b in zip(values, values[1:]):  # the end of each move is not its waypoint exactly
        assert any(x + (y - x) != y for x, y in zip(a, b)), (a, b)
    t = np.arange(1400) * ts
    assert all(tw in t for tw in times)
    c = r["paper"].reference(gen, t)
    _assert_same_bits(c, [gen(tk) for tk in t])
    for tw, v in zip(times, values):
        want = np.concatenate([v, np.zeros(8)])
        np.testing.assert_array_equal(c[t == tw][0], want)
        np.testing.assert_array_equal(gen(tw), want)


def test_a_reference_is_computed_once_exactly_when_it_is_constant(runners):
    """The loops compute the reference once per run when it cannot change with time, at every
    sample otherwise: the runner's rule says 1 exactly for the references whose values move over
    the flight and 0 for those that stay put, as the Python generator's `is_constant` does;
    steps, a single waypoint or a frequency without amplitude move nothing."""
    cfg, r = runners

    def channel(i, x):
        return tuple(x if k == i else 0.0 for k in range(4))

    gens = [Generator(), Generator(step=(8.0, 0.5, 0.5, 0.5))]
    gens += [Generator(step=channel(i, 1.0)) for i in range(4)]
    gens += [Generator(frequency=channel(i, 2.0)) for i in range(4)]
    gens += [Generator(waypoints=((1.0, 1.0, 0.1, 0.1, 0.1),))]
    minus = (-0.0,) * 4  # zeros of either sign, held as the generator holds them
    gens += [Generator(ramp=minus, amplitude=minus, waypoints=((1.0, 1.0, 0.1, 0.1, 0.1),))]
    gens += [Generator(ramp=channel(i, 0.1)) for i in range(4)]
    gens += [Generator(amplitude=channel(i, 0.1), frequency=(1.0,) * 4) for i in range(4)]
    gens += [
        Generator(waypoints=((0.2, 0.0, 0.0, 0.0, 0.0), (0.5, *channel(i, 0.3)))) for i in range(4)
    ]
    t = np.arange(1000) * cfg.sample_time
    for gen in gens:
        c = r["paper"].reference(gen, t)
        _assert_same_bits(c, [gen(tk) for tk in t])
        moves = bool(np.ptp(c, axis=0).max() > 0)
        assert moves == (not gen.is_constant()), gen
        assert r["paper"].reference_varies(gen) == int(moves), gen


def test_the_batch_loop_flies_ramps_sinusoids_and_waypoints_like_the_python_loop(runners, tmp_path):
    cfg, r = runners
    sc = _wavy(cfg)
    program = laws.build(cfg)
    tr = simulate(
        ReferenceController(program),
        make_plant(cfg, sc),
        sc,
        cfg.sample_time,
        program.state_names(),
    )
    v = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
    d = np.array([[a, 1.0, 0.0] for a in WAVY["disturbance"][2:]])  # the paper plant's channels
    steps = len(tr.t) - 1
    xs, us, _ = r["paper"].trajectory(steps, v, d, sc.reference, 8)
    assert np.abs(xs - tr.x).max() <= 1e-9
    assert np.abs(us - tr.u).max() <= 1e-9 * np.abs(tr.u).max()
    assert np.abs(tr.ref[:, 4]).max() > 0.5  # the reference moved
    # the lane loop reads the same generator
    lanes = batch.BatchRunner(batch.sources(cfg, "paper", 1, batch.machine_isa()), tmp_path)
    vs, ds = np.tile(v, (3, 1)), np.tile(d, (3, 1, 1))
    bounds = np.array(montecarlo.DIVERGENCE)
    np.testing.assert_array_equal(
        lanes.run(steps, steps // 2, vs, ds, sc.reference, bounds),
        lanes.run(steps, steps // 2, vs, ds, sc.reference, bounds, loop="batch"),
    )
    row = dict(zip(batch.OUT_FIELDS, lanes.run(steps, 0, vs, ds, sc.reference, bounds)[0]))
    e = tr.tracking_error()
    np.testing.assert_allclose(
        [row[f"max_e_{a}"] for a in ("z", "phi", "theta", "psi")],
        np.abs(e).max(axis=0),
        rtol=1e-6,
    )


def test_a_campaign_flies_the_configurations_ramp_and_sinusoid(tmp_path):
    path = tmp_path / "wavy.toml"
    path.write_text(
        DEFAULT_TOML.read_text()
        + '\n[[scenario]]\nname = "hover"\nduration = 3.0\n'
        + '\n[[scenario]]\nname = "wavy"\nduration = 3.0\nwindow = [1.0, 3.0]\n'
        "ramp = [0.2, 0.0, 0.0, 0.0]\namplitude = [0.0, 0.1, 0.1, 0.0]\n"
        "frequency = [0.0, 2.0, 1.0, 0.0]\nbounds = [0.05, 0.02, 0.02, 0.02]\n"
    )
    out = tmp_path / "mc.npz"
    proc = run_cli(
        "montecarlo",
        path,
        "--scenario",
        "wavy",
        "--runs",
        8,
        "--duration",
        3,
        "--out",
        out,
        "--workers",
        1,
    )
    assert proc.returncode == 0, proc.stderr
    assert "for t >= 1 s" in proc.stdout  # wavy's window, not hover's second half
    data = np.load(out)
    assert not data["diverged"].any()
    # along a 0.2 m/s climb a run ends near z = 0.6 m: its final error is small, not 0.6 m
    assert np.abs(data["final_error"][:, 0]).max() < 0.05
    assert (out.with_suffix("") / "mc_worst.png").stat().st_size > 10_000


def test_a_thrust_limit_below_the_weight_is_reached_in_every_run_and_said(tmp_path):
    """Hovering needs U1 = m g (eq. 11 at rest): with u_max[0] below the lightest drawn vehicle's
    weight, every run's U1 is clamped at that limit, and the summary says so; the moments,
    limited far above what the scenario asks, are at no limit."""
    cfg = laws.load_config(cfgmod.shipped_config_path("crazyflie"))
    g = 9.81
    lightest = (1 - 0.1) * cfg.vehicle.m
    lo, hi = list(cfg.guards.u_min), list(cfg.guards.u_max)
    hi[0] = 0.8 * lightest * g
    hi[1:] = [100 * h for h in hi[1:]]
    lo[1:] = [100 * v for v in lo[1:]]
    cfg = dataclasses.replace(
        cfg, strict=False, guards=dataclasses.replace(cfg.guards, u_min=tuple(lo), u_max=tuple(hi))
    )
    r = montecarlo.run(cfg, montecarlo.Campaign(8, 2.0, seed=5, spread=0.1, perturbed=("m",)))
    np.testing.assert_array_equal(r.column("max_U1"), np.full(8, hi[0]))
    assert r.at_limit().tolist() == [[True, False, False, False]] * 8
    text = "\n".join(montecarlo.summary(r))
    assert f"U1     {hi[0]:.4g} / {hi[0]:.4g} ({hi[0]:.4g}), 8 of 8" in text
    assert "U2" in text and ", 0 of 8" in text.split("U2", 1)[1].splitlines()[0]
    out = tmp_path / "r.npz"
    r.save(out)
    data = np.load(out)
    assert str(data["scenario"]) == montecarlo.scenario_of(cfg).name
    np.testing.assert_array_equal(data["bounds"], r.bounds)
