"""Every constant of the virtual AR.Drone 2.0, each with where it comes from.

"fact: ardrone2.md" marks a value stated in /work/shared/target/ardrone2.md (the facts about
the drone, cross-checked there against three open-source autopilots). "unverified: from the
configuration" marks a value the facts do not give, taken from the vehicle's configuration
(`asmcgen/configs/ardrone2.toml`). "unverified: chosen" marks a modelling choice of the emulator
where neither says anything; each such choice is named in the README. Nothing here comes from
the firmware: the emulator checks the firmware, it does not echo it.
"""

from __future__ import annotations

import math

# --- GPIO (fact: ardrone2.md) ---------------------------------------------------------------
PIN_MOTOR_SELECT = (171, 172, 173, 174)  # fact: ardrone2.md, select motors 1-4 (outputs)
PIN_CUTOUT_RESET = 175  # fact: ardrone2.md, resets the cut-out flip-flop
PIN_CUTOUT = 176  # fact: ardrone2.md, reads the cut-out line (input)
PIN_NAV_RESET = 177  # fact: ardrone2.md, navboard reset, high = running
PIN_LEDS = (180, 181)  # fact: ardrone2.md, green/red LED of the motor board
OUTPUT_PINS = (*PIN_MOTOR_SELECT, PIN_CUTOUT_RESET, PIN_NAV_RESET, *PIN_LEDS)
INPUT_PINS = (PIN_CUTOUT,)
MODE_INPUT, MODE_OUT_LOW, MODE_OUT_HIGH = 0, 1, 2  # fact: ardrone2.md, direction modes
# unverified: chosen. The facts say 176 "reads the cut-out line" and that the autopilots disarm
# "when it trips" without the level: high is taken as tripped.
CUTOUT_TRIPPED_LEVEL = 1
# unverified: chosen. "~2 s" of 175 low at the start of the init (fact: ardrone2.md); the
# emulator accepts anything from 1 s on.
CUTOUT_RESET_MIN_S = 1.0

# --- Motor board (fact: ardrone2.md) ---------------------------------------------------------
MOTOR_BAUD = 115200  # fact: ardrone2.md
CMD_MOTOR_INIT = 0xE0  # fact: ardrone2.md, reply 0xE0 0x00
REPLY_MOTOR_INIT = bytes((0xE0, 0x00))  # fact: ardrone2.md
CMD_MULTICAST_START = 0xA0  # fact: ardrone2.md, sent five times
MULTICAST_COUNT = 5  # fact: ardrone2.md
PWM_MAX = 511  # fact: ardrone2.md, 9-bit values
PWM_CAP = 500  # fact: ardrone2.md, Paparazzi's airframe cap
SPEED_PACKET_LEN = 5  # fact: ardrone2.md, 001aaaaa aaaabbbb ... ddddddd0
LED_PACKET_LEN = 2  # fact: ardrone2.md, 011rrrr0 000gggg0
# unverified: chosen. The facts say the board stops the motors when the commands stop coming,
# not after how long.
SPEED_TIMEOUT_S = 0.1

# Board motors, seen from above with the nose forward (fact: ardrone2.md):
# 1 front-left, 2 front-right, 3 rear-right, 4 rear-left; 1 and 3 clockwise, 2 and 4 not.
# Body frame of the plant: x forward, y left, z up, so front = +x and left = +y.
MOTOR_POSITION_SIGNS = ((+1, +1), (+1, -1), (-1, -1), (-1, +1))  # (x sign, y sign) of 1..4
MOTOR_CLOCKWISE = (True, False, True, False)  # seen from above

# Thrust curve. unverified: from the configuration and from the fact "hovers at about
# PWM 330" (fact: ardrone2.md, Paparazzi's airframe, 0.655 of PWM 500 with the indoor hull):
# rotor speed proportional to PWM (unverified: chosen), thrust kf * omega^2 with the
# configuration's kf, scaled so that four rotors at PWM_HOVER carry the configured mass.
PWM_HOVER = 330  # fact: ardrone2.md (about)
# unverified: chosen. First-order lag of a rotor's speed behind its PWM (no figure published).
MOTOR_TAU_S = 0.03

# --- Navigation board (fact: ardrone2.md) ---------------------------------------------------
NAV_BAUD = 460800  # fact: ardrone2.md
CMD_NAV_START, CMD_NAV_STOP, CMD_NAV_CALIB = 0x01, 0x02, 0x17  # fact: ardrone2.md
FRAME_LEN = 60  # fact: ardrone2.md, 30 little-endian 16-bit words
FRAME_SIZE_WORD = 0x3A  # fact: ardrone2.md, word 0 = 58
FRAME_PERIOD_S = 0.005  # fact: ardrone2.md, about 200 Hz
ACC_NEUTRAL = 2048  # fact: ardrone2.md
ACC_LSB_PER_G = 512.0  # fact: ardrone2.md
GYRO_LSB_PER_DPS = 16.4  # fact: ardrone2.md
SONAR_OFFSET = 880  # fact: ardrone2.md, counts that read 0 m
SONAR_M_PER_COUNT = 0.00047  # fact: ardrone2.md
SONAR_MAX_M = 2.2  # fact: ardrone2.md, used below about 2.2 m
SONAR_NEW_ECHO = 0x8000  # fact: ardrone2.md, bit 15
# unverified: chosen. The facts give bit 15 "new echo" but not the sonar's rate: one echo every
# 8th frame (25 Hz); between echoes the last range is repeated with bit 15 clear.
SONAR_EVERY_N_FRAMES = 8
# Word indices of the frame (fact: ardrone2.md, the table word by word).
W_SIZE, W_SEQ, W_ACC, W_GYRO, W_TEMP_ACC, W_TEMP_GYRO, W_SONAR = 0, 1, 2, 5, 8, 9, 10
W_ECHO = 11  # 11-18: echo start, end, association, distance, curve time/value/ref, n
W_SUM_ECHO = 19  # 19-20, 32-bit
W_GRADIENT, W_ECHO_INIT, W_PRESSURE, W_PRESSURE_TEMP, W_MAG, W_CHECKSUM = 21, 22, 23, 25, 26, 29
# BMP180 calibration reply to 0x17: 22 bytes big-endian (fact: ardrone2.md). The values are the
# example of Bosch's BMP180 data sheet (unverified: chosen, any calibration would do).
BMP180_CALIBRATION = (408, -72, -14383, 32741, 32757, 23153, 6190, 4, -32768, -8711, 2868)
UNSIGNED_CALIBRATION = (3, 4, 5)  # AC4, AC5, AC6 are unsigned in the BMP180's table
# The data sheet's example raw values: UT = 27898 and UP = 23843 read 15.0 degC and 69964 Pa.
BMP180_UT, BMP180_UP = 27898, 23843  # unverified: chosen
BMP180_UP_PER_M = -1.0  # unverified: chosen, ~12 Pa per metre at oss 0

# unverified: chosen. Sensor imperfections (none published): white noise and constant biases.
ACC_NOISE_COUNTS = 1.5
GYRO_NOISE_COUNTS = 2.0
ACC_BIAS_COUNTS = (6.0, -4.0, 9.0)
GYRO_BIAS_COUNTS = (25.0, -18.0, 12.0)
SONAR_NOISE_COUNTS = 3.0
# unverified: chosen. The magnetometer's axes are not in the facts; the Earth field is given
# in the raw frame (x forward, y left, z up) of a level drone heading north, in counts.
MAG_FIELD_COUNTS = (180.0, 0.0, -420.0)
TEMP_ACC, TEMP_GYRO = 1400, 1500  # unverified: chosen raw temperatures

G0 = 9.80665  # standard gravity: one "g" of the accelerometer

DEG = math.pi / 180.0
