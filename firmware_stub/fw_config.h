/*
 * Compile-time parameters of the firmware, each overridable with -DNAME=value. Counts are in
 * control ticks (the configuration's sample time: 5 ms for ardrone2.toml). Values marked
 * "assumed" come from public descriptions of the AR.Drone 2.0, not from a measurement on a
 * vehicle: calibrate them before flight.
 *
 * The thrust curve and the PWM cap are not here: they come from the configuration's [motors]
 * table (asmcgen/configs/ardrone2.toml), which `asmcgen build` passes as -DFW_THRUST_K2,
 * -DFW_THRUST_K1 and -DFW_PWM_MAX, so that the firmware, the virtual drone and the vehicle's
 * thrust limit read one curve; and the rotor range the mixer keeps each rotor in, as
 * -DFW_THRUST_MIN and -DFW_THRUST_MAX: vehicle.thrust_min/thrust_max, which the configuration
 * refuses unless thrust_max is the curve at pwm_max (without them, the curve at the PWM limits).
 */
#ifndef FW_CONFIG_H
#define FW_CONFIG_H

/* Failsafe: this many ticks without a fresh navdata frame (a new sequence number with a good
 * checksum) is a fault; the motors are at 0 on that tick. */
#ifndef FW_STALE_TICKS
#define FW_STALE_TICKS 8u
#endif
/* Failsafe: a roll or pitch estimate beyond this (rad) is a crash or a wrong estimate. */
#ifndef FW_MAX_TILT_RAD
#define FW_MAX_TILT_RAD 1.0
#endif

/* Failsafe: a specific force more than this (rad) from body z for this many frames in a row
 * means the vehicle lies on its side or tumbles (in steady flight a quadrotor's accelerometer
 * reads along its thrust, whatever its attitude). */
#ifndef FW_ACC_TILT_RAD
#define FW_ACC_TILT_RAD 1.2f
#endif
#ifndef FW_ACC_TILT_FRAMES
#define FW_ACC_TILT_FRAMES 5u
#endif

/* Motor command limits while armed (9-bit PWM; the cap comes with the thrust curve). */
#ifndef FW_PWM_MIN
#define FW_PWM_MIN 0
#endif

/* Raw navboard units (ardrone2.md): accelerometer neutral 2048 and 512 LSB per g, gyro 16.4
 * LSB per deg/s. The offsets are calibrated at rest; the scales are assumed. */
#ifndef FW_ACC_LSB_PER_G
#define FW_ACC_LSB_PER_G 512.0f
#endif
#ifndef FW_GYRO_LSB_PER_DPS
#define FW_GYRO_LSB_PER_DPS 16.4f
#endif
/* The navboard streams a frame every 5 ms (about 200 Hz); the estimator integrates over the
 * frame periods the sequence numbers say have passed. */
#ifndef FW_NAV_PERIOD_S
#define FW_NAV_PERIOD_S 0.005f
#endif
/* At most this many navboard bytes are read per tick: above the 230 bytes a tick that the
 * port's 460800 baud can carry, so that a stream that never pauses cannot hold the loop. */
#ifndef FW_NAV_BYTES_PER_TICK
#define FW_NAV_BYTES_PER_TICK 256
#endif

/* Estimator: weight of the gyro in the complementary filter of roll and pitch per sample, and
 * the gains of the altitude observer (sonar position, accelerometer-driven). */
#ifndef FW_COMPLEMENTARY_ALPHA
#define FW_COMPLEMENTARY_ALPHA 0.98f
#endif
#ifndef FW_ALT_GAIN_Z
#define FW_ALT_GAIN_Z 0.1f
#endif
/* Velocity gain per echo: at the 25 Hz echo rate, with the position gain 0.1, 0.1 places the
 * observer's poles at about 1.6 rad/s, damping 0.8 (1.0 gave damping 0.25 and put a wrong
 * echo's whole error into the velocity). */
#ifndef FW_ALT_GAIN_DZ
#define FW_ALT_GAIN_DZ 0.1f
#endif
/* Sonar innovation gate (m): an echo farther than this from the altitude estimate (tilt
 * compensated) is rejected. 0.25 m is 12 frames of the 0.5 m/s climb between two echoes. */
#ifndef FW_SONAR_GATE_M
#define FW_SONAR_GATE_M 0.25f
#endif
/* While flying (climb or hold): this many navboard frame periods (one per control tick, 5 ms)
 * without an accepted echo, or an altitude estimate above the sonar's 2.2 m, starts the
 * landing; an arm without an accepted echo this recent does not take off. 100 frames: 0.5 s,
 * 12 echoes missed. */
#ifndef FW_SONAR_LOST_FRAMES
#define FW_SONAR_LOST_FRAMES 100u
#endif
#ifndef FW_SONAR_MAX_ALT_M
#define FW_SONAR_MAX_ALT_M 2.2
#endif
/* Frames averaged after the navboard starts streaming (vehicle at rest, level) for the gyro
 * and accelerometer biases: 1 s. */
#ifndef FW_CALIBRATION_SAMPLES
#define FW_CALIBRATION_SAMPLES 200
#endif

/* Flight sequence (sequence.h): ramps in m/s, the landing's floor, what counts as on the
 * ground, and the altitude flown when --alt is not given. */
#ifndef FW_CLIMB_RATE
#define FW_CLIMB_RATE 0.5
#endif
#ifndef FW_LAND_RATE
#define FW_LAND_RATE 0.3
#endif
#ifndef FW_LAND_FLOOR_M
#define FW_LAND_FLOOR_M (-0.2)
#endif
#ifndef FW_GROUND_M
#define FW_GROUND_M 0.10
#endif
#ifndef FW_GROUND_TICKS
#define FW_GROUND_TICKS 40u
#endif
#ifndef FW_LAND_TIMEOUT_TICKS
#define FW_LAND_TIMEOUT_TICKS 400u
#endif
#ifndef FW_DEFAULT_ALT_M
#define FW_DEFAULT_ALT_M 1.0
#endif

/* Operator channel: ignored tokens are reported at most once per this many ticks (1 s). */
#ifndef FW_OP_LOG_TICKS
#define FW_OP_LOG_TICKS 200u
#endif

/* Props-off motor test: each board motor in turn at this PWM for this many ticks (1 s). */
#ifndef FW_MOTOR_TEST_PWM
#define FW_MOTOR_TEST_PWM 50
#endif
#ifndef FW_MOTOR_TEST_TICKS
#define FW_MOTOR_TEST_TICKS 200
#endif

/* Motor board: the cut-out flip-flop's reset is held this long (ardrone2.md: ~2 s), and each
 * reply of the init handshake is awaited this long. */
#ifndef FW_CUTOUT_RESET_NS
#define FW_CUTOUT_RESET_NS 2000000000LL
#endif
#ifndef FW_REPLY_TIMEOUT_MS
#define FW_REPLY_TIMEOUT_MS 100
#endif

#endif /* FW_CONFIG_H */
