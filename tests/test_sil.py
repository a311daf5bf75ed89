"""Software-in-the-loop: the generated C, compiled with gcc and loaded through cffi, against the
Python reference evaluation of the same law."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from asmcgen import pipeline, sil
from asmcgen.laws.base import REFERENCE_FIELDS, ReferenceController
from asmcgen.reference import Generator
from asmcgen.sil import (
    CLOSED_LOOP_TOL,
    DOUBLE_REL_TOL,
    FLOAT_ULP_TOL,
    closed_loop_agreement,
    magnitude_function,
    random_samples,
    step_agreement,
)
from asmcgen.sim import SCENARIOS, make_plant

from conftest import make_config, run_cli


@pytest.mark.parametrize("switching", ["sign", "sat", "tanh"])
def test_per_step_agreement_in_double(compiled, switching):
    _, program, c = compiled("double", switching)
    a = step_agreement(program, c, n=10_000, seed=11)
    assert a.passed and a.max_rel_error <= DOUBLE_REL_TOL, a


@pytest.mark.parametrize("switching", ["sign", "sat", "tanh"])
def test_per_step_agreement_in_float(compiled, switching):
    _, program, c = compiled("float", switching)
    assert c.dtype == np.float32
    a = step_agreement(program, c, n=10_000, seed=12)
    assert a.passed and a.max_ulps <= FLOAT_ULP_TOL, a
    assert a.excluded <= 100, a  # only samples whose s sits within rounding of sgn's jump


def test_per_step_check_catches_a_wrong_coefficient(tmp_path):
    """The check can fail: C built from a law with one gain off by 1e-9 relative is refused."""
    cfg = make_config()
    program, _ = pipeline.generate(cfg)
    wrong = make_config(**{"asmc.gamma": [4, 0.005, 3.2, 10, 3.2, 15, 220 * (1 + 1e-9), 1]})
    _, c_wrong = pipeline.c_controller(wrong, tmp_path)
    a = step_agreement(program, c_wrong, n=2000, seed=1)
    assert not a.passed and a.worst_output == "next beta7_hat"


@pytest.mark.parametrize(
    "key,value,output",
    [
        ("asmc.gamma", [4, 0.005, 3.2, 10, 3.2, 15, 220 * (1 + 1e-5), 1], "next beta7_hat"),
        ("asmc.k", [1000 * (1 + 1e-5), 20, 20, 1000], "u.U1"),
        ("asmc.c", [1, 4, 4, 4 * (1 + 1e-5)], "u.U4"),
    ],
)
def test_float_check_catches_a_gain_wrong_by_1e_5(tmp_path, key, value, output):
    program, _ = pipeline.generate(make_config(precision="float"))
    _, c_wrong = pipeline.c_controller(make_config(precision="float", **{key: value}), tmp_path)
    a = step_agreement(program, c_wrong, n=2000, seed=1)
    assert not a.passed and a.max_ulps > FLOAT_ULP_TOL and a.worst_output == output, a


def test_closed_loop_agreement_in_double(compiled):
    cfg, program, c = compiled("double", "sat")
    sc = SCENARIOS["paper"]
    loop, tc, tr = closed_loop_agreement(
        program, c, make_plant(cfg, sc), sc, cfg.sample_time, CLOSED_LOOP_TOL["double"]
    )
    assert loop.passed and loop.max_state_error <= 1e-9, loop
    assert loop.steps == 20001
    assert np.abs(tc.x[-1] - tc.x[0]).max() > 1  # it flew: an identity would also "agree"


def test_sil_report_in_float_passes_with_the_tracking_the_paper_claims(compiled):
    cfg, program, c = compiled("float", "sat")
    sc = SCENARIOS["paper"]
    r = sil.run(cfg, program, c, make_plant(cfg, sc), sc, samples=2000, seed=12)
    assert r.passed and r.bounded, r.lines()
    # (c) is the paper's claim for section 4.1: 0.02 m and 0.01 rad for t in [10, 20] s
    assert sc.bounds == (0.02, 0.01, 0.01, 0.01) and sc.window == (10.0, 20.0)
    assert r.lines()[-1] == "SIL passed"
    assert any(line.startswith("(a) per step, max error [ulps of terms]") for line in r.lines())
    # (b) gives each of its three measures its own verdict against the same limit
    rows = [
        line
        for line in r.lines()
        if line.startswith(("(b) closed loop", "    max |U_C", "    max |est_C"))
    ]
    limit = f"{CLOSED_LOOP_TOL['float']:12.1e}"
    assert len(rows) == 3 and all(row.endswith(f"{limit}  ok") for row in rows), rows
    assert r.loop.state_passed and r.loop.command_passed and r.loop.estimate_passed


def test_sil_report_fails_on_tracking_that_misses_the_scenario_bounds(compiled):
    """Held to the paper's bounds over t in [1, 2] s, where the step to 8 m is still settling
    (the sliding surface decays as exp(-c1 t), c1 = 1 1/s), the C still agrees with the
    reference step for step and in closed loop, but the report fails on (c) alone."""
    cfg, program, c = compiled("double", "sat")
    sc = dataclasses.replace(SCENARIOS["paper"], duration=2.0, window=(1.0, 2.0))
    r = sil.run(cfg, program, c, make_plant(cfg, sc), sc, samples=500, seed=1)
    assert r.step.passed and r.loop.passed and not r.tracking_passed and not r.passed
    assert r.tracking_error[0] > 1.0  # metres: exp(-1) of the 8 m step is still to go
    assert r.lines()[-1] == "SIL FAILED" and any(
        line.startswith("(c) C loop, max |e_z|") and line.endswith("FAIL") for line in r.lines()
    )


def test_sil_command_prints_the_report_and_passes():
    proc = run_cli("sil", "--samples", "2000")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "(a) per step, max relative error" in proc.stdout
    assert "(b) closed loop" in proc.stdout and proc.stdout.rstrip().endswith("SIL passed")


def test_generated_c_agrees_with_casadis_own_code_generation(compiled, tmp_path):
    """CasADi's `Function.generate` of the reference function, compiled with the same gcc, is a
    second, independent printer of the same graph: the emitted C must agree with it."""
    import subprocess

    import cffi

    from asmcgen.build import host_compiler
    from asmcgen.sil import random_samples

    _, program, c = compiled("double", "sat")
    f = program.function("oracle")
    cg = ca.CodeGenerator("oracle.c", {"with_header": False})
    cg.add(f)
    cg.generate(str(tmp_path) + "/")
    lib = tmp_path / "liboracle.so"
    subprocess.run(
        [
            host_compiler(),
            "-O2",
            "-fPIC",
            "-shared",
            str(tmp_path / "oracle.c"),
            "-o",
            str(lib),
            "-lm",
        ],
        check=True,
    )
    ffi = cffi.FFI()
    ffi.cdef("int oracle(const double** arg, double** res, long long* iw, double* w, int mem);")
    so = ffi.dlopen(str(lib))
    p = program.parameter_values()
    y, ref, x = random_samples(2000, program.state_size(), seed=5)
    w = ffi.new("double[]", max(f.sz_w(), 1))
    iw = ffi.new("long long[]", max(f.sz_iw(), 1))
    u_o, x_o = ffi.new("double[]", 4), ffi.new("double[]", program.state_size())
    res = ffi.new("double*[]", [u_o, x_o] + [ffi.NULL] * max(f.sz_res() - 2, 0))
    for i in range(len(y)):
        ins = [ffi.new("double[]", v.tolist()) for v in (y[i], ref[i], x[i], p)]
        arg = ffi.new("const double*[]", ins + [ffi.NULL] * max(f.sz_arg() - 4, 0))
        assert so.oracle(arg, res, iw, w, 0) == 0
        c.set_state(x[i])
        u = c.step(y[i], ref[i])
        np.testing.assert_array_equal(u, np.frombuffer(ffi.buffer(u_o), float))
        np.testing.assert_array_equal(c.state(), np.frombuffer(ffi.buffer(x_o), float))


def test_two_instances_do_not_share_state(compiled):
    """Interleaving two states in one loaded library gives each the run it has alone."""
    _, program, c = compiled("double", "sat")
    ffi, lib = c.ffi, c.lib
    rng = np.random.default_rng(4)
    ys = rng.normal(size=(50, 8)) * 0.2
    ref = ffi.new("asmc_reference *", {"z": 8.0, "phi": 0.5})
    refs = [ref, ffi.new("asmc_reference *", {"z": 1.0, "psi": -0.3})]
    states = [ffi.new("asmc_state *"), ffi.new("asmc_state *")]
    u = ffi.new("asmc_command *")
    for s in states:
        lib.asmc_initialize(s)
    interleaved = [[], []]
    for y in ys:
        for i in (0, 1):
            meas = ffi.new(
                "asmc_measurement *",
                dict(zip(("z", "phi", "theta", "psi", "dz", "dphi", "dtheta", "dpsi"), y.tolist())),
            )
            assert lib.asmc_step(states[i], meas, refs[i], u) == 0
            interleaved[i].append((u.U1, u.U2, u.U3, u.U4))
    for i in (0, 1):
        alone = ReferenceController(program)
        r = np.array([getattr(refs[i], f) for f in REFERENCE_FIELDS])
        expected = [alone.step(y, r) for y in ys]
        np.testing.assert_array_equal(np.array(interleaved[i]), np.array(expected))


class _ExactFromFloatInputs:
    """A controller of float precision whose arithmetic is exact: it keeps its inputs and state
    as float structs do (rounded to float32) and evaluates the law in double. Only the rounding
    of the inputs separates it from the reference, so a check that rounds them first must find
    no error at all, and one that evaluates the reference at the unrounded doubles must not."""

    dtype = np.float32

    def __init__(self, program):
        self.f, self.p = program.function(), program.parameter_values()
        self.x = np.zeros(program.state_size(), np.float32)

    def set_state(self, x):
        self.x = np.asarray(x, np.float32)

    def step(self, y, ref):
        u, x_next = self.f(np.float32(y), np.float32(ref), self.x.astype(float), self.p)
        self.x_next = np.asarray(x_next, float).ravel()
        return np.asarray(u, float).ravel()

    def state(self):
        return self.x_next


def test_float_check_rounds_its_inputs_to_float_first():
    program, _ = pipeline.generate(make_config(precision="float"))
    exact = step_agreement(program, _ExactFromFloatInputs(program), n=500, seed=5)
    assert exact.passed and exact.max_ulps == 0.0, exact
    # and the rounding is what makes the difference: at the unrounded doubles the reference
    # disagrees with the same controller
    f, p = program.function(), program.parameter_values()
    y, ref, x = random_samples(500, program.state_size(), seed=5)
    c = _ExactFromFloatInputs(program)
    worst = 0.0
    for k in range(500):
        c.set_state(x[k])
        u_ref = np.asarray(f(y[k], ref[k], x[k], p)[0], float).ravel()
        worst = max(
            worst,
            float(np.max(np.abs(c.step(y[k], ref[k]) - u_ref) / np.maximum(np.abs(u_ref), 1e-300))),
        )
    assert worst > 1e3 * DOUBLE_REL_TOL


def test_copysign_carries_the_magnitude_of_its_first_operand():
    """copysign(a, b) is exact and as large as a: its rounding-error magnitude is that of a, and
    what uses it sees its value. M(copysign(a, b) * c) = |c| M(a) + |copysign(a, b)| M(c)
    = 2 |a| |c| for inputs a, b, c (M of an input is its magnitude)."""
    a, b, c = (ca.SX.sym(n) for n in "abc")
    f = ca.Function("f", [a, b, c], [ca.copysign(a, b) * c, ca.copysign(a, b) + 0 * c])
    m_prod, m_sum, conditioned = magnitude_function(f)(-3.0, 2.0, 5.0)
    assert float(m_prod) == 2 * 3.0 * 5.0
    assert float(m_sum) == 3.0 and float(conditioned) == 1.0


def test_closed_loop_check_catches_a_controller_that_flies_differently(compiled, tmp_path):
    """The closed-loop check can fail: over 1 s of the paper scenario, C built from a law with
    gamma7 wrong by 1e-3 relative flies finitely but apart from the reference."""
    import dataclasses

    cfg, program, _ = compiled("double", "sat")
    wrong = make_config(**{"asmc.gamma": [4, 0.005, 3.2, 10, 3.2, 15, 220 * (1 + 1e-3), 1]})
    _, c_wrong = pipeline.c_controller(wrong, tmp_path)
    sc = dataclasses.replace(SCENARIOS["paper"], duration=1.0)
    loop, tc, tr = closed_loop_agreement(
        program, c_wrong, make_plant(cfg, sc), sc, cfg.sample_time, CLOSED_LOOP_TOL["double"]
    )
    assert np.all(np.isfinite(tc.x)) and loop.max_estimate_error > CLOSED_LOOP_TOL["double"]
    # the measures: the state absolutely, each command and each estimate relative to the
    # largest magnitude of its own channel in the reference flight
    diff_u, diff_e = np.abs(tc.u - tr.u), np.abs(tc.estimates - tr.estimates)
    assert loop.max_state_error == np.abs(tc.x - tr.x).max()
    assert loop.max_command_error == max(
        diff_u[:, i].max() / np.abs(tr.u[:, i]).max() for i in range(4)
    )
    assert loop.max_estimate_error == diff_e.max()
    assert loop.max_estimate_rel_error == max(
        diff_e[:, i].max() / np.abs(tr.estimates[:, i]).max() for i in range(diff_e.shape[1])
    )
    assert not loop.passed, loop
    # each measure beyond the limit fails on its own: a finite flight is no excuse for its state
    assert loop.max_state_error > CLOSED_LOOP_TOL["double"] and not loop.state_passed, loop
    assert loop.max_command_error > CLOSED_LOOP_TOL["double"] and not loop.command_passed, loop
    assert not loop.estimate_passed, loop
    # a limit is inclusive: held to exactly the error it flew with, each measure passes
    for measure, verdict in (
        ("max_command_error", "command_passed"),
        ("max_state_error", "state_passed"),
        ("max_estimate_rel_error", "estimate_passed"),
    ):
        limit = getattr(loop, measure)
        assert limit > 0
        again, _, _ = closed_loop_agreement(
            program, c_wrong, make_plant(cfg, sc), sc, cfg.sample_time, limit
        )
        assert getattr(again, measure) == limit and getattr(again, verdict), (measure, again)


class _GoesNonFinite(ReferenceController):
    """The reference law, whose command turns to NaN from the `at`-th step on."""

    def __init__(self, program, at):
        super().__init__(program)
        self.at, self.k = at, 0

    def initialize(self):
        super().initialize()
        self.k = 0

    def step(self, y, ref):
        u = super().step(y, ref)
        self.k += 1
        return u if self.k <= self.at else np.full_like(u, np.nan)


def test_a_flight_that_turns_non_finite_fails_the_state_check():
    """A NaN in the flown state is never within any tolerance, however generous: the state
    check fails, as does the whole agreement, and the measured error says NaN."""
    cfg = make_config()
    program, _ = pipeline.generate(cfg)
    sc = dataclasses.replace(SCENARIOS["paper"], duration=0.2)
    loop, tc, tr = closed_loop_agreement(
        program, _GoesNonFinite(program, 150), make_plant(cfg, sc), sc, cfg.sample_time, 1e300
    )
    assert np.all(np.isfinite(tr.x)) and np.isnan(tc.x[-1]).any() and np.isfinite(tc.x[150]).all()
    assert not loop.state_passed and not loop.passed, loop
    assert np.isnan(loop.max_state_error), loop


class _ReportsAnOffset(ReferenceController):
    """The reference law, flying exactly as it does, whose reported estimate `index` is off by
    `offset`."""

    def __init__(self, program, index, offset):
        super().__init__(program)
        self.index, self.offset = index, offset

    def state(self):
        x = super().state()
        x[self.index] += self.offset
        return x


def test_an_estimate_that_stays_at_zero_is_held_to_the_limit_absolutely():
    """Climbing straight up without disturbance, the attitude channels never leave zero, and
    nor do their estimates: having no scale of their own, their errors count absolutely. The
    same flight agrees with itself; an error of 1e-12 in such an estimate is within the limit
    of 1e-9, one of 1e-6 is not; relative to its own scale the climb's estimates are held."""
    cfg = make_config()
    program, _ = pipeline.generate(cfg)
    sc = dataclasses.replace(
        SCENARIOS["paper"],
        duration=0.2,
        reference=Generator(step=(8.0, 0.0, 0.0, 0.0)),
        disturbance=lambda t: [0.0] * 6,
    )
    names = program.state_names()
    tol = CLOSED_LOOP_TOL["double"]

    def check(controller):
        loop, _, tr = closed_loop_agreement(
            program, controller, make_plant(cfg, sc), sc, cfg.sample_time, tol
        )
        return loop, np.abs(tr.estimates).max(axis=0)

    loop, scale = check(ReferenceController(program))
    still = [names.index(n) for n in ("beta3_hat", "beta8_hat", "delta2_hat", "delta4_hat")]
    assert np.all(scale[still] == 0) and scale[names.index("beta1_hat")] > 0.1
    assert loop.passed and loop.max_estimate_rel_error == 0.0, loop
    for i in still:
        near, _ = check(_ReportsAnOffset(program, i, 1e-12))
        assert near.estimate_passed and near.max_estimate_rel_error == 1e-12, (names[i], near)
        far, _ = check(_ReportsAnOffset(program, i, 1e-6))
        assert not far.estimate_passed and far.max_estimate_rel_error == 1e-6, (names[i], far)
        assert far.state_passed and far.command_passed and not far.passed, far
    i = names.index("beta1_hat")  # held relative to its own scale, about 0.52 kg
    near, _ = check(_ReportsAnOffset(program, i, 0.5e-9 * scale[i]))
    assert near.estimate_passed, near
    far, _ = check(_ReportsAnOffset(program, i, 2e-9 * scale[i]))
    assert not far.estimate_passed and far.max_estimate_rel_error > tol, far


def test_a_quotient_carries_the_relative_magnitudes_of_both_operands():
    """First-order propagation through q = a / b: M(q) = M(a)/|b| + |q| M(b)/|b|, which for
    inputs is 2 |a|/|b|; and what uses q sees its value: M(q c) = |c| M(q) + |q| |c|."""
    a, b, c = (ca.SX.sym(n) for n in "abc")
    f = ca.Function("f", [a, b, c], [a / b, (a / b) * c])
    m_q, m_qc, _ = magnitude_function(f)(-3.0, 2.0, 5.0)
    assert float(m_q) == 2 * 3.0 / 2.0
    assert float(m_qc) == 5.0 * 3.0 + 1.5 * 5.0


def test_a_comparison_is_exact_and_what_uses_it_sees_its_value():
    """A comparison is 0 or 1 exactly (no rounding error of its own); a product with it has the
    magnitude of the other factor where the comparison holds, and none where it does not. At
    equality, where a rounding of either operand flips it, the sample is not conditioned (not
    held to any tolerance), and clear of it, it is."""
    a, b, c = (ca.SX.sym(n) for n in "abc")
    ops = (a < b, a <= b, a == b, a != b)
    f = ca.Function("f", [a, b, c], [op * c for op in ops])
    for x, y in ((1.0, 2.0), (2.0, 2.0), (3.0, 2.0)):
        *m, conditioned = magnitude_function(f)(x, y, 5.0)
        truth = (x < y, x <= y, x == y, x != y)
        assert [float(v) for v in m] == [5.0 * t for t in truth], (x, y)
        assert float(conditioned) == (0.0 if x == y else 1.0), (x, y)


def test_tracking_is_held_to_the_bounds_only_by_a_law_that_claims_them():
    """(c) passes when every channel's max |e| is within its bound (a bound reached exactly is
    met), fails when one is beyond, and never fails a law that does not claim the bounds."""
    sc = SCENARIOS["paper"]
    bounds = np.asarray(sc.bounds)

    def report(error, bounded):
        return sil.SilReport(
            "asmc", "asmc", "double", 0.001, "", 0, None, None, sc, "paper", error, bounded
        )

    assert report(0.5 * bounds, True).tracking_passed
    assert report(bounds.copy(), True).tracking_passed
    for channel in range(4):
        beyond = bounds.copy()
        beyond[channel] *= 1.5
        assert not report(beyond, True).tracking_passed, channel
        assert report(beyond, False).tracking_passed, channel


def _verdicts(step_ok, loop_ok, error, bounded=True, precision="double"):
    """A SilReport of given verdicts (x, U, estimates) and tracking errors, for its table."""
    sc = SCENARIOS["paper"]
    tol = CLOSED_LOOP_TOL[precision]
    step = sil.StepAgreement(100, 0, 1e-13, 2.0, "u.U1", step_ok)
    measured = [0.5 * tol if ok else 2 * tol for ok in loop_ok]
    loop = sil.LoopAgreement(
        1001, measured[0], measured[1], measured[2], tol, all(loop_ok), measured[2], *loop_ok
    )
    return sil.SilReport(
        "asmc", "asmc", precision, 0.001, "", 0, step, loop, sc, "paper", error, bounded
    )


def test_the_sil_verdict_needs_all_three_checks_and_the_table_marks_each():
    """SIL passes only when (a), (b) and (c) all pass; each row of the table carries its own
    mark: (b)'s three measures one each, (c) a bound reached exactly as met, and only reported
    for a law that does not claim the bounds; (a) in the measure of its precision."""
    bounds = np.asarray(SCENARIOS["paper"].bounds)
    for step_ok in (True, False):
        for loop_ok in ((True,) * 3, (False, True, True), (True, False, True), (True, True, False)):
            for tracking_ok in (True, False):
                error = bounds * (1.0 if tracking_ok else 1.5)
                r = _verdicts(step_ok, loop_ok, error)
                want = step_ok and all(loop_ok) and tracking_ok
                assert r.passed == want and r.tracking_passed == tracking_ok
                lines = r.lines()
                assert lines[-1] == ("SIL passed" if want else "SIL FAILED")
                marks = [line.rsplit("  ", 1)[1] for line in lines if line.endswith(("ok", "FAIL"))]
                expect = [step_ok, *loop_ok] + [tracking_ok] * 4
                assert marks == [{True: "ok", False: "FAIL"}[m] for m in expect], lines
    one = bounds.copy()
    one[2] *= 1.5
    lines = _verdicts(True, (True,) * 3, one).lines()
    rows = [line for line in lines if line.startswith("(c)")]
    assert [row.endswith("FAIL") for row in rows] == [False, False, True, False]
    w = SCENARIOS["paper"].window
    assert [row.split(" for t in ")[0] for row in rows] == [
        f"(c) C loop, max |e_{a}|" for a in ("z", "phi", "theta", "psi")
    ]
    assert all(f" for t in [{w[0]:g}, {w[1]:g}] s " in row for row in rows), rows
    assert all(row.endswith("  ok") for k, row in enumerate(rows) if k != 2)
    unclaimed = _verdicts(True, (True,) * 3, one, bounded=False)
    assert unclaimed.passed
    rows = [line for line in unclaimed.lines() if line.startswith("(c)")]
    assert len(rows) == 4 and all(row.endswith("(reported)") for row in rows)
    for precision, head, other in (
        ("double", "(a) per step, max relative error", "(a) per step, max error [ulps"),
        ("float", "(a) per step, max error [ulps of terms]", "(a) per step, max relative"),
    ):
        lines = _verdicts(True, (True,) * 3, bounds, precision=precision).lines()
        assert sum(line.startswith(head) for line in lines) == 1, lines
        assert not any(line.startswith(other) for line in lines), lines


def test_random_samples_spread_over_the_flight_envelope():
    """The per-step check's samples cover the envelope, both signs of everything: height
    within 10 m, angles within 1.3 rad (Assumption 2: below pi/2), rates within 5 per second,
    the references near the measurement (a unit Gaussian apart) with their second derivatives
    within 10, and the law's state within 5; the same seed draws the same samples."""
    n, size = 4000, 12
    y, ref, x = random_samples(n, size, seed=3)
    assert y.shape == (n, 8) and ref.shape == (n, len(REFERENCE_FIELDS)) and x.shape == (n, size)

    def spread(a, bound):
        """Within +-bound, each column reaching beyond 90 % of it on both sides."""
        return (
            np.all(np.abs(a) <= bound)
            and np.all(a.min(axis=0) < -0.9 * bound)
            and (np.all(a.max(axis=0) > 0.9 * bound))
        )

    assert spread(y[:, :1], 10) and spread(y[:, 1:4], 1.3) and spread(y[:, 4:8], 5)
    assert spread(ref[:, 8:], 10) and spread(x, 5)
    gap = ref[:, :8] - y
    assert np.all(np.abs(gap.mean(axis=0)) < 0.1) and np.all(np.abs(gap.std(axis=0) - 1) < 0.05)
    again = random_samples(n, size, seed=3)
    assert all(np.array_equal(a, b) for a, b in zip((y, ref, x), again))
    assert not np.array_equal(random_samples(n, size, seed=4)[0], y)


class _TinyLaw:
    """A law of two states, one parameter, and a command U4 that is exactly zero whatever the
    inputs: the program interface the per-step check reads."""

    def function(self):
        y, r = ca.SX.sym("y", 8), ca.SX.sym("ref", 12)
        x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 1)
        u = ca.vertcat(p * (r[0] - y[0]) + x[0], ca.sin(y[1]) * x[1], y[2] * r[2], ca.SX(0))
        x_next = ca.vertcat(x[0] + 0.001 * (r[0] - y[0]), 0.5 * x[1] - y[4])
        return ca.Function("tiny", [y, r, x, p], [u, x_next])

    def state_size(self):
        return 2

    def state_names(self):
        return ("a", "b")

    def parameter_values(self):
        return np.array([2.0])


class _Evaluates:
    """Evaluates a program in double, U1 off by the relative amount `bump`; `dtype` says
    which precision the check holds it to (its inputs are already rounded in float)."""

    def __init__(self, program, dtype, bump=0.0):
        self.f, self.p, self.dtype, self.bump = (
            program.function(),
            program.parameter_values(),
            dtype,
            bump,
        )

    def set_state(self, x):
        self.x = np.asarray(x, float)

    def step(self, y, ref):
        u, x_next = (np.asarray(v, float).ravel() for v in self.f(y, ref, self.x, self.p))
        self.x_next = x_next
        u[0] *= 1 + self.bump
        return u

    def state(self):
        return self.x_next


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_an_exact_zero_output_agrees_and_each_limit_is_inclusive(dtype, monkeypatch):
    """An output that both sides compute as exactly zero is no error (not 0/0); a controller
    that computes the program exactly passes with no error at all; one with U1 off by a small
    relative amount is measured there, and passes a limit equal to its measure but not one
    just below it."""
    law = _TinyLaw()
    exact = step_agreement(law, _Evaluates(law, dtype), n=300, seed=4)
    assert exact.passed and exact.max_rel_error == 0 and exact.max_ulps == 0, exact
    bump = 1e-13 if dtype is np.float64 else 1e-6
    off = step_agreement(law, _Evaluates(law, dtype, bump), n=300, seed=4)
    assert off.worst_output == "u.U1" and off.passed, off
    assert bump / 2 < off.max_rel_error < 2 * bump, off
    limit, measure = (
        ("DOUBLE_REL_TOL", off.max_rel_error)
        if dtype is np.float64
        else ("FLOAT_ULP_TOL", off.max_ulps)
    )
    monkeypatch.setattr(sil, limit, measure)
    assert step_agreement(law, _Evaluates(law, dtype, bump), n=300, seed=4).passed
    monkeypatch.setattr(sil, limit, np.nextafter(measure, 0))
    assert not step_agreement(law, _Evaluates(law, dtype, bump), n=300, seed=4).passed


def test_the_float_per_step_limit_is_16_ulps_of_the_terms():
    """Errors scale with a controller's relative error: one that errs by 15.5 ulps of the terms
    at worst passes the float check, one at 16.5 fails it."""
    law = _TinyLaw()
    first = step_agreement(law, _Evaluates(law, np.float32, 1e-6), n=300, seed=4)
    per_bump = first.max_ulps / 1e-6
    for ulps, passes in ((15.5, True), (16.5, False)):
        a = step_agreement(law, _Evaluates(law, np.float32, ulps / per_bump), n=300, seed=4)
        assert abs(a.max_ulps - ulps) < 1e-6 and a.passed == passes, (ulps, a)


class _ScalesItsEstimates(ReferenceController):
    """The reference law at the precision `dtype`, whose reported estimates are off by the
    relative amount `rel` once it flies (after `initialize`), not in the per-step check."""

    def __init__(self, program, dtype, rel):
        super().__init__(program)
        self.dtype, self.rel, self.flying = dtype, rel, False

    def initialize(self):
        super().initialize()
        self.flying = True

    def set_state(self, x):
        self.x = np.asarray(x, float).copy()

    def state(self):
        return super().state() * (1 + self.rel) if self.flying else super().state()


@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_closed_loop_is_held_to_1e_9_in_double_and_1e_3_in_float(precision):
    """`sil` holds the estimates of the flight to 1e-9 of their scale in double and to 1e-3 in
    float (1 mm / 1 mrad, 2e4 float steps): half the limit passes, twice it fails."""
    cfg = make_config(precision=precision)
    program, _ = pipeline.generate(cfg)
    sc = dataclasses.replace(SCENARIOS["paper"], duration=0.2, window=(0.1, 0.2))
    dtype = np.float64 if precision == "double" else np.float32
    limit = {"double": 1e-9, "float": 1e-3}[precision]
    for rel, passes in ((0.5 * limit, True), (2 * limit, False)):
        c = _ScalesItsEstimates(program, dtype, rel)
        r = sil.run(cfg, program, c, make_plant(cfg, sc), sc, samples=50, seed=1)
        assert r.step.passed and r.loop.state_passed and r.loop.command_passed, r.lines()
        assert r.loop.estimate_passed == passes, (rel, r.lines())
        assert rel / 2 < r.loop.max_estimate_rel_error < 2 * rel, r.loop


class _ScalesACommand(ReferenceController):
    """The reference law, its command `index` scaled by 1 + rel (and flown so)."""

    def __init__(self, program, index, rel):
        super().__init__(program)
        self.index, self.rel = index, rel

    def step(self, y, ref):
        u = super().step(y, ref)
        u[self.index] *= 1 + self.rel
        return u


def test_each_command_is_held_relative_to_its_own_channel():
    """A small roll step asks for a roll torque far below a newton-metre: U2 off by 1e-6 of
    itself is 1e-6 relative to U2's own largest magnitude (not to any larger unit), and the
    pitch and yaw channels, which the reference never moves and the controller leaves at
    exactly zero too, agree."""
    cfg = make_config()
    program, _ = pipeline.generate(cfg)
    sc = dataclasses.replace(
        SCENARIOS["paper"],
        duration=0.2,
        reference=Generator(step=(8.0, 1e-4, 0.0, 0.0)),
        disturbance=lambda t: [0.0] * 6,
    )
    loop, tc, tr = closed_loop_agreement(
        program, _ScalesACommand(program, 1, 1e-6), make_plant(cfg, sc), sc, cfg.sample_time, 1e-3
    )
    top = np.abs(tr.u).max(axis=0)
    assert 0 < top[1] < 0.1 and np.all(top[2:] == 0) and np.all(tc.u[:, 2:] == 0), top
    ratios = np.abs(tc.u - tr.u).max(axis=0)[:2] / top[:2]
    assert loop.max_command_error == ratios.max() and ratios.argmax() == 1, ratios
    assert abs(loop.max_command_error - 1e-6) < 1e-7 and loop.command_passed, loop
