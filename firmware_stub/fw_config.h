/*
 * Compile-time parameters of the firmware, each overridable with -DNAME=value.
 * Values marked "assumed" come from public descriptions of the AR.Drone 2.0, not from a
 * measurement on a vehicle: calibrate them before flight.
 */
#ifndef FW_CONFIG_H
#define FW_CONFIG_H

/* Failsafe: navdata older than this stops the motors (s). The navboard streams at ~200 Hz. */
#ifndef FW_STALE_NAVDATA_S
#define FW_STALE_NAVDATA_S 0.05
#endif

/* Thrust curve of one motor, F = FW_THRUST_K2 pwm^2 + FW_THRUST_K1 pwm (N), pwm in 0..511.
 * Assumed: 2.0 N per motor at full command, quadratic. */
#ifndef FW_THRUST_K2
#define FW_THRUST_K2 7.659e-6
#endif
#ifndef FW_THRUST_K1
#define FW_THRUST_K1 0.0
#endif
/* Motor command limits while armed (9-bit PWM). */
#ifndef FW_PWM_MIN
#define FW_PWM_MIN 0
#endif
#ifndef FW_PWM_MAX
#define FW_PWM_MAX 511
#endif

/* Raw navboard units (assumed): accelerometer offset and LSB per g, gyro LSB per deg/s,
 * sonar: bit 15 flags a valid echo, bits 14..0 count 30 per cm. */
#ifndef FW_ACC_OFFSET
#define FW_ACC_OFFSET 2048.0f
#endif
#ifndef FW_ACC_LSB_PER_G
#define FW_ACC_LSB_PER_G 512.0f
#endif
#ifndef FW_GYRO_LSB_PER_DPS
#define FW_GYRO_LSB_PER_DPS 16.4f
#endif
#ifndef FW_SONAR_M_PER_LSB
#define FW_SONAR_M_PER_LSB (0.01f / 30.0f)
#endif

/* Estimator: weight of the gyro in the complementary filter of roll and pitch per sample, and
 * the gains of the altitude observer (sonar position, accelerometer-driven). */
#ifndef FW_COMPLEMENTARY_ALPHA
#define FW_COMPLEMENTARY_ALPHA 0.98f
#endif
#ifndef FW_ALT_GAIN_Z
#define FW_ALT_GAIN_Z 0.1f
#endif
#ifndef FW_ALT_GAIN_DZ
#define FW_ALT_GAIN_DZ 1.0f
#endif
/* Samples averaged at start-up (vehicle at rest, level) for the gyro and accelerometer biases. */
#ifndef FW_CALIBRATION_SAMPLES
#define FW_CALIBRATION_SAMPLES 200
#endif

/* The reference flown on the vehicle: hover at this altitude (m), level, heading held. */
#ifndef FW_HOVER_ALTITUDE_M
#define FW_HOVER_ALTITUDE_M 1.0
#endif

#endif /* FW_CONFIG_H */
