"""The motor board: four motor controllers behind one serial line and four select lines, a
cut-out flip-flop, and the speed packets that set the four PWMs. Written from the facts
(ardrone2.md, "Motors"); every departure of the firmware from them is recorded in `errors`."""

from __future__ import annotations

from dataclasses import dataclass, field

from . import facts
from .gpio import Gpio

# unverified: chosen. When a controller answers: a few byte times at 115200 baud.
REPLY_LATENCY_NS = 300_000


def decode_speed(packet: bytes) -> tuple[int, int, int, int]:
    """`001aaaaa aaaabbbb bbbbbccc ccccccdd ddddddd0` -> (a, b, c, d), motors 1..4
    (fact: ardrone2.md)."""
    v = int.from_bytes(packet, "big")
    a, b, c, d = ((v >> s) & 0x1FF for s in (28, 19, 10, 1))
    return a, b, c, d


def encode_speed(pwm) -> bytes:
    """The inverse, for the emulator's own tests of the decoder."""
    v = 1 << 37
    for p, s in zip(pwm, (28, 19, 10, 1)):
        v |= (int(p) & 0x1FF) << s
    return v.to_bytes(5, "big")


@dataclass
class Controller:
    position: int  # board motor 1..4
    state: str = "off"  # off -> awaiting-address (after 0xE0) -> addressed
    address: int | None = None


@dataclass
class MotorBoard:
    gpio: Gpio
    errors: list[str] = field(default_factory=list)
    replies: list[tuple[int, bytes]] = field(default_factory=list)  # (due ns, bytes)
    packets: list[tuple[int, tuple[int, int, int, int]]] = field(default_factory=list)
    leds: list[tuple[int, bytes]] = field(default_factory=list)
    tripped: bool = True  # the cut-out flip-flop, set at power-up (unverified: chosen)
    multicast: int = 0
    started: bool = False
    reset_low_since: int | None = None
    first_reset_done: bool = False
    blocked: int | None = None  # fault injection: board motor 1..4 blocked
    init_log: list[str] = field(default_factory=list)
    _buf: bytearray = field(default_factory=bytearray)

    def __post_init__(self):
        self.controllers = [Controller(k + 1) for k in range(4)]

    # -- the cut-out flip-flop and its reset line 175 -------------------------------------------
    def cutout_line(self) -> int:
        tripped = self.tripped or self.blocked is not None
        return facts.CUTOUT_TRIPPED_LEVEL if tripped else 1 - facts.CUTOUT_TRIPPED_LEVEL

    def on_gpio(self, pin: int, t: int) -> None:
        if pin != facts.PIN_CUTOUT_RESET:
            return
        level = self.gpio.driven(pin)
        if level == 0:
            self.reset_low_since = t
            return
        if self.reset_low_since is None:
            return
        held = (t - self.reset_low_since) * 1e-9
        self.reset_low_since = None
        self.tripped = False
        self.blocked = None
        if not self.first_reset_done:
            self.first_reset_done = True
            self.init_log.append("cut-out reset")
            if held < facts.CUTOUT_RESET_MIN_S:
                self.errors.append(
                    f"t={t * 1e-9:.3f}: cut-out reset held low {held:.3f} s, not ~2 s"
                )
        elif self.multicast >= facts.MULTICAST_COUNT and not self.started:
            self.started = True
            self.init_log.append("start pulse")

    def block(self, motor: int) -> None:
        """Fault injection: a blocked motor trips the cut-out line."""
        self.blocked = motor
        self.tripped = True

    # -- bytes from the firmware ---------------------------------------------------------------
    def selected(self) -> list[int]:
        return [k for k, pin in enumerate(facts.PIN_MOTOR_SELECT) if self.gpio.driven(pin) == 0]

    def receive(self, t: int, data: bytes) -> None:
        for b in data:
            if self.started:
                self._speed_byte(t, b)
            else:
                self._init_byte(t, b)

    def _reply(self, t: int, data: bytes) -> None:
        self.replies.append((t + REPLY_LATENCY_NS, data))

    def _init_byte(self, t: int, b: int) -> None:
        sel = self.selected()
        when = f"t={t * 1e-9:.3f}"
        if not self.first_reset_done:
            self.errors.append(f"{when}: byte 0x{b:02X} before the cut-out reset")
            return
        if len(sel) == 1:
            c = self.controllers[sel[0]]
            if c.state == "awaiting-address":
                c.address, c.state = b, "addressed"
                self.init_log.append(f"motor {c.position} address {b}")
                if b != c.position:
                    self.errors.append(
                        f"{when}: motor {c.position} (select pin "
                        f"{facts.PIN_MOTOR_SELECT[sel[0]]}) given address {b}"
                    )
                self._reply(t, bytes((b,)))  # unverified: chosen, the reply echoes it
            elif b == facts.CMD_MOTOR_INIT:
                c.state = "awaiting-address"
                self.init_log.append(f"motor {c.position} 0xE0")
                self._reply(t, facts.REPLY_MOTOR_INIT)
            else:
                self.errors.append(f"{when}: motor {c.position}: byte 0x{b:02X} where 0xE0 was due")
        elif len(sel) == 4:
            if b != facts.CMD_MULTICAST_START:
                self.errors.append(f"{when}: byte 0x{b:02X} to all motors before the start")
                return
            missing = [c.position for c in self.controllers if c.state != "addressed"]
            if missing:
                self.errors.append(f"{when}: multicast start with motors {missing} not addressed")
                return
            self.multicast += 1
            self.init_log.append("0xA0")
            if self.multicast > facts.MULTICAST_COUNT:
                self.errors.append(f"{when}: more than {facts.MULTICAST_COUNT} 0xA0")
            self._reply(t, bytes((facts.CMD_MULTICAST_START,)))  # unverified: chosen, an echo
        elif not sel:
            self.errors.append(f"{when}: byte 0x{b:02X} with no motor selected")
        else:
            self.errors.append(
                f"{when}: byte 0x{b:02X} with motors {[k + 1 for k in sel]} selected at once"
            )

    def _speed_byte(self, t: int, b: int) -> None:
        buf = self._buf
        if not buf and b >> 5 not in (0b001, 0b011):
            self.errors.append(
                f"t={t * 1e-9:.3f}: byte 0x{b:02X} is not the start of a speed or LED command"
            )
            return
        buf.append(b)
        need = facts.SPEED_PACKET_LEN if buf[0] >> 5 == 0b001 else facts.LED_PACKET_LEN
        if len(buf) < need:
            return
        packet = bytes(buf)
        buf.clear()
        if packet[-1] & 1:
            self.errors.append(f"t={t * 1e-9:.3f}: command {packet.hex()} ends in a 1 bit")
            return
        if need == facts.SPEED_PACKET_LEN:
            self.packets.append((t, decode_speed(packet)))
        else:
            self.leds.append((t, packet))

    # -- what the rotors get ---------------------------------------------------------------------
    def pwm_at(self, t: int) -> tuple[int, int, int, int]:
        """The PWMs driving the rotors at time t: the last packet's, unless the board has not
        started, the cut-out has tripped, or packets stopped coming."""
        if not self.started or self.tripped or self.blocked is not None or not self.packets:
            return (0, 0, 0, 0)
        t_last, pwm = self.packets[-1]
        if (t - t_last) * 1e-9 > facts.SPEED_TIMEOUT_S:
            return (0, 0, 0, 0)
        a, b, c, d = (min(p, facts.PWM_MAX) for p in pwm)
        return a, b, c, d
