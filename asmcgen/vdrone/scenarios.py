"""The flights of `asmcgen vdrone`: `hover` (arm on the ground, take off to 1 m, hold, land,
disarm) and `bench` (the paper's section 4.2: the drone on a test bench in a fan's wind, ASMC,
LQR and ADRC each flown through the same firmware).

Wind -> torque (an assumption, not a measurement): the fan blows on the drone's side; the
disturbance torque on the bench is tau = C_WIND * v |v| * WIND_AXES in the body frame, a
dynamic pressure times an area times a lever arm folded into one coefficient. C_WIND is chosen
so that Case 1's 2.7 m/s needs about 4 % of the hover thrust as a roll differential.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .emulator import T0_NS, Event, Run
from .fly import fly
from .plant import Bench

C_WIND = 1.0e-3  # N m / (m/s)^2: an assumption (see above)
WIND_AXES = (1.0, 0.4, 0.0)  # roll mostly, some pitch: the fan is off the side axis
ARM_AFTER_INIT_S = 2.0  # s after the first speed packet: calibration done
# The bench starts level: the firmware calibrates its biases while the drone sits still before
# arming, as on the ground (see the README for what a tilted start does).
BENCH_INITIAL_ATTITUDE = (0.0, 0.0, 0.0)
BENCH_DURATION_S = 30.0  # s of flight after arming (the paper's figures: ~30 s)
BENCH_SETTLE_S = 5.0  # s after arming before the attitude bound applies
BENCH_BOUND_RAD = 0.05  # the README's bound on |roll|, |pitch| in bench
HOVER_ALT_M = 1.0
HOVER_HOLD = (5.0, 10.0)  # s after arming: the window of the altitude bound
HOVER_LAND_AT_S = 10.0  # s after arming: the land command
HOVER_END_S = 16.0  # s after arming
HOVER_BOUND_M = 0.1  # the README's bound on |z - 1 m| in the hold window


def wind_case1(t: float) -> float:
    """Case 1: a constant 2.7 m/s (paper, section 4.2)."""
    return 2.7


def wind_case2(t: float) -> float:
    """Case 2: a time-varying wind like the paper's Fig. 14 (a slow swell between about 1.5
    and 4 m/s with faster gusts on it; the figure's exact trace is not published as data)."""
    return max(
        0.0,
        2.7 + 1.0 * math.sin(2 * math.pi * t / 12.0) + 0.4 * math.sin(2 * math.pi * t / 3.1 + 0.7),
    )


WINDS = {"case1": wind_case1, "case2": wind_case2}


def wind_torque(speed, start: float):
    """Body torque of the fan's wind, switched on at `start` (s, virtual)."""
    axes = np.array(WIND_AXES)

    def torque(t: float):
        if t < start:
            return np.zeros(3)
        v = speed(t - start)
        return C_WIND * v * abs(v) * axes

    return torque


@dataclass
class Flight:
    name: str
    run: Run
    arm_time: float  # s, virtual

    def window(self, t0: float, t1: float):
        t = self.run.samples["t"] - self.arm_time
        return (t >= t0) & (t <= t1)


def fly_hover(flyable, cfg, workdir: Path, seed: int = 1) -> Flight:
    events = [
        Event(ARM_AFTER_INIT_S, "stdin", b"a", after="init"),
        Event(ARM_AFTER_INIT_S + HOVER_LAND_AT_S, "stdin", b"l", after="init"),
    ]
    run = fly(
        flyable,
        cfg,
        workdir,
        duration=ARM_AFTER_INIT_S + HOVER_END_S,
        events=events,
        args=("--alt", str(HOVER_ALT_M)),
        seed=seed,
    )
    return Flight("hover", run, _arm_time(run))


def fly_bench(
    flyable,
    cfg,
    workdir: Path,
    case: str,
    duration: float = BENCH_DURATION_S,
    seed: int = 1,
    free=(0, 1),
) -> Flight:
    events = [Event(ARM_AFTER_INIT_S, "stdin", b"a", after="init")]
    # The wind starts at arming; the first speed packet comes after the cut-out reset (~2 s).
    holder: dict[str, Callable[[float], np.ndarray]] = {}

    def torque(t):
        if "f" not in holder:
            return np.zeros(3)
        return holder["f"](t)

    def start_wind(drone):
        holder["f"] = wind_torque(WINDS[case], (drone.now - T0_NS) * 1e-9)

    events.append(Event(ARM_AFTER_INIT_S, "call", start_wind, after="init"))
    run = fly(
        flyable,
        cfg,
        workdir,
        duration=ARM_AFTER_INIT_S + duration,
        events=events,
        bench=Bench(height=HOVER_ALT_M, free=tuple(free)),
        seed=seed,
        args=("--alt", str(HOVER_ALT_M)),
        wind_torque=torque,
        initial_attitude=BENCH_INITIAL_ATTITUDE,
    )
    return Flight(f"bench-{case}", run, _arm_time(run))


def _arm_time(run: Run) -> float:
    for t, ev in run.applied:
        if ev.kind == "stdin" and b"a" in ev.value:
            return t
    return float("nan")


# -- metrics ------------------------------------------------------------------------------------
def hover_metrics(f: Flight) -> dict:
    s = f.run.samples
    hold = f.window(*HOVER_HOLD)
    t_pwm, pwm = f.run.pwm()
    after_end = t_pwm > f.arm_time + HOVER_END_S - 1.0
    return {
        "max abs(z - 1 m) in hold (m)": float(np.max(np.abs(s["z"][hold] - HOVER_ALT_M))),
        "max abs roll, pitch in hold (rad)": float(
            np.max(np.abs(np.concatenate([s["roll"][hold], s["pitch"][hold]])))
        ),
        "height at the end (m)": float(s["z"][-1]),
        "PWM at the end": float(np.max(pwm[after_end])) if after_end.any() else float("nan"),
    }


def bench_metrics(f: Flight) -> dict:
    s = f.run.samples
    w = f.window(BENCH_SETTLE_S, 1e9)
    roll, pitch = s["roll"][w], s["pitch"][w]
    return {
        "rms roll (rad)": float(np.sqrt(np.mean(roll**2))),
        "max abs roll (rad)": float(np.max(np.abs(roll))),
        "rms pitch (rad)": float(np.sqrt(np.mean(pitch**2))),
        "max abs pitch (rad)": float(np.max(np.abs(pitch))),
    }


# -- output -------------------------------------------------------------------------------------
def write_csv(f: Flight, path: Path) -> None:
    s = f.run.samples
    keys = list(s)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_since_arm", *keys])
        for i in range(len(s["t"])):
            w.writerow([f"{s['t'][i] - f.arm_time:.4f}", *(f"{s[k][i]:.6g}" for k in keys)])


def commanded_torques(run: Run, cfg):
    """Roll, pitch and yaw torques the firmware's PWMs ask for, through the thrust curve: the
    controller outputs as the motors see them."""
    from .plant import Plant

    plant = Plant(cfg.vehicle, motors=getattr(cfg, "motors", None))
    t, pwm = run.pwm()
    speed = plant.speed_of_pwm(pwm)
    thrust = plant.kf * speed**2
    return t, np.array([plant.body_torque(row) for row in thrust]).reshape(-1, 3)


def plot_bench(flights: dict, cfg, out: Path, case: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for law, f in flights.items():
        s = f.run.samples
        for i, k in enumerate(("roll", "pitch")):
            ax[i].plot(s["t"] - f.arm_time, s[k], label=law.upper())
    for i, k in enumerate(("roll (rad)", "pitch (rad)")):
        ax[i].axhline(0.0, color="k", lw=0.5, ls="--")
        ax[i].set_ylabel(k)
        ax[i].legend()
    ax[1].set_xlabel("time since arming (s)")
    fig.suptitle(f"Tracking of 0 rad on the virtual bench, {case} (cf. Figs. 13, 18)")
    paths.append(_save(fig, out / f"bench-{case}-tracking.png"))
    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for law, f in flights.items():
        t, tau = commanded_torques(f.run, cfg)
        for i in range(2):
            ax[i].plot(t - f.arm_time, tau[:, i], label=law.upper(), lw=0.8)
    ax[0].set_ylabel("roll torque (N m)")
    ax[1].set_ylabel("pitch torque (N m)")
    ax[1].set_xlabel("time since arming (s)")
    for a in ax:
        a.legend()
    fig.suptitle(f"Controller outputs as torques from the PWMs, {case} (cf. Figs. 12, 17)")
    paths.append(_save(fig, out / f"bench-{case}-outputs.png"))
    fig, ax = plt.subplots(1, 1, figsize=(8, 3))
    f = next(iter(flights.values()))
    s = f.run.samples
    t = s["t"] - f.arm_time
    ax.plot(t, [WINDS[case](x) if x >= 0 else 0.0 for x in t])
    ax.set_ylabel("wind speed (m/s)")
    ax.set_xlabel("time since arming (s)")
    fig.suptitle(f"Wind, {case} (cf. Fig. 14)")
    paths.append(_save(fig, out / f"bench-{case}-wind.png"))
    return paths + plot_estimates(flights, out, case)


def firmware_log(run: Run) -> dict | None:
    """The firmware's `--log` (its own view: measured states, U1..U4, PWMs), column by column,
    with `t`, the virtual time of each tick: one tick per speed packet from the first one."""
    if run.firmware_log is None:
        return None
    rows = [line.split(",") for line in Path(run.firmware_log).read_text().splitlines()]
    log = {
        k: np.array([float(r[i]) for r in rows[1:]]) for i, k in enumerate(rows[0]) if k != "status"
    }
    t_pwm, _ = run.pwm()
    n = min(len(t_pwm), len(log["tick"]))
    log = {k: v[-n:] for k, v in log.items()}
    log["t"] = t_pwm[-n:]
    return log


def plot_estimates(flights: dict, out: Path, case: str) -> list[Path]:
    """The firmware's attitude estimate (from its log) against the plant's (cf. Figs. 10, 15:
    the paper's adaptive estimates are not in the log; these are the estimator's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for law, f in flights.items():
        log = firmware_log(f.run)
        if log is None:
            continue
        s = f.run.samples
        for i, (k, lk) in enumerate((("roll", "phi"), ("pitch", "theta"))):
            (line,) = ax[i].plot(s["t"] - f.arm_time, s[k], lw=0.8, label=f"{law.upper()} plant")
            ax[i].plot(
                log["t"] - f.arm_time,
                log[lk],
                lw=0.8,
                ls="--",
                color=line.get_color(),
                label=f"{law.upper()} firmware's estimate",
            )
    ax[0].set_ylabel("roll (rad)")
    ax[1].set_ylabel("pitch (rad)")
    ax[1].set_xlabel("time since arming (s)")
    ax[0].legend(fontsize=7, ncol=3)
    fig.suptitle(f"The firmware's attitude estimate against the plant, {case}")
    return [_save(fig, out / f"bench-{case}-estimates.png")]


def plot_hover(f: Flight, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = f.run.samples
    t = s["t"] - f.arm_time
    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    ax[0].plot(t, s["z"])
    ax[0].axhline(HOVER_ALT_M, color="k", lw=0.5, ls="--")
    ax[0].set_ylabel("height (m)")
    for k in ("roll", "pitch", "yaw"):
        ax[1].plot(t, s[k], label=k)
    ax[1].set_ylabel("attitude (rad)")
    ax[1].legend()
    for i in range(4):
        ax[2].plot(t, s[f"pwm{i + 1}"], label=f"motor {i + 1}", lw=0.8)
    ax[2].set_ylabel("PWM")
    ax[2].set_xlabel("time since arming (s)")
    ax[2].legend()
    fig.suptitle("Hover on the virtual AR.Drone 2.0: take off to 1 m, hold, land")
    return [_save(fig, out / "hover.png")]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def metrics_table(rows: list[tuple[str, dict]]) -> str:
    keys = list(rows[0][1])
    lines = ["| flight | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for name, m in rows:
        lines.append(f"| {name} | " + " | ".join(f"{m[k]:.4g}" for k in keys) + " |")
    return "\n".join(lines) + "\n"
