"""The drone's GPIO as the firmware sees it through the 'p' ioctls of /dev/gpio: every
direction, write and read recorded with its virtual time, and checked against the facts."""

from __future__ import annotations

import errno
from collections.abc import Callable
from dataclasses import dataclass, field

from . import facts


@dataclass
class GpioEvent:
    t: float
    op: str  # "dir", "write", "read"
    pin: int
    value: int


@dataclass
class Gpio:
    events: list[GpioEvent] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    # unverified: chosen. The stock system leaves the pins outputs (fact: ardrone2.md); their
    # levels at power-up are not given: selects and the cut-out reset high, navboard running.
    level: dict[int, int] = field(
        default_factory=lambda: {
            **{p: 1 for p in facts.PIN_MOTOR_SELECT},
            facts.PIN_CUTOUT_RESET: 1,
            facts.PIN_NAV_RESET: 1,
            **{p: 0 for p in facts.PIN_LEDS},
        }
    )
    output: dict[int, bool] = field(default_factory=lambda: {p: True for p in facts.OUTPUT_PINS})
    directions_set: set[int] = field(default_factory=set)
    cutout_line: Callable[[], int] = lambda: 0  # the motor board's cut-out flip-flop
    on_change: Callable[[int, int], None] = lambda pin, t: None  # boards watching their lines

    def driven(self, pin: int) -> int:
        """The level a board sees. An output set to input floats; taken as high (pull-up,
        unverified: chosen), which deselects a motor and keeps the navboard out of reset...
        except that a select line that floats is never low, so addressing fails."""
        if not self.output.get(pin, False):
            return 1
        return self.level.get(pin, 0)

    def direction(self, t: int, pin: int, mode: int) -> int:
        self.events.append(GpioEvent(t, "dir", pin, mode))
        known = set(facts.OUTPUT_PINS) | set(facts.INPUT_PINS)
        if pin not in known:
            self.errors.append(f"t={t:.3f}: direction of unknown pin {pin}")
            return -errno.EINVAL
        if mode not in (facts.MODE_INPUT, facts.MODE_OUT_LOW, facts.MODE_OUT_HIGH):
            self.errors.append(f"t={t:.3f}: pin {pin}: direction mode {mode} is not 0, 1 or 2")
            return -errno.EINVAL
        if pin in self.directions_set:
            self.errors.append(
                f"t={t:.3f}: pin {pin}: direction set again (at most once, at start-up)"
            )
        self.directions_set.add(pin)
        if pin in facts.OUTPUT_PINS and mode == facts.MODE_INPUT:
            self.errors.append(
                f"t={t:.3f}: pin {pin} is an output; mode 0 makes it an undriven input"
            )
        if pin in facts.INPUT_PINS and mode != facts.MODE_INPUT:
            self.errors.append(f"t={t:.3f}: pin {pin} is the cut-out input; mode {mode} drives it")
        before = self.driven(pin)
        self.output[pin] = mode != facts.MODE_INPUT
        if mode != facts.MODE_INPUT:
            self.level[pin] = 1 if mode == facts.MODE_OUT_HIGH else 0
        if self.driven(pin) != before:
            self.on_change(pin, t)
        return 0

    def write(self, t: int, pin: int, value: int) -> int:
        self.events.append(GpioEvent(t, "write", pin, value))
        if pin not in facts.OUTPUT_PINS:
            self.errors.append(f"t={t:.3f}: write to pin {pin}, not an output")
            return -errno.EINVAL
        if value not in (0, 1):
            self.errors.append(f"t={t:.3f}: pin {pin}: value {value} is not 0 or 1")
        before = self.driven(pin)
        self.level[pin] = 1 if value else 0
        if self.driven(pin) != before:
            self.on_change(pin, t)
        return 0

    def read(self, t: float, pin: int) -> tuple[int, int]:
        if pin == facts.PIN_CUTOUT:
            value = self.cutout_line()
        elif pin in facts.OUTPUT_PINS:
            value = self.driven(pin)
        else:
            self.events.append(GpioEvent(t, "read", pin, -1))
            self.errors.append(f"t={t:.3f}: read of unknown pin {pin}")
            return -errno.EINVAL, 0
        self.events.append(GpioEvent(t, "read", pin, value))
        return 0, value

    def writes(self, pin: int) -> list[tuple[float, int]]:
        return [(e.t, e.value) for e in self.events if e.op == "write" and e.pin == pin]
