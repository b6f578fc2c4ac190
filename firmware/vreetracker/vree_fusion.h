/* Portable orientation-filter core of the VreeTracker (thesis 4.5, 5.2.3).
 *
 * A line-by-line port of vreelab.inertial.ComplementaryFilter (and the thesis' MahonyFilter) in
 * single precision, with fixed-size state and no allocation. C99; compiles as C++ too. Only
 * <math.h> and <stdint.h>: it builds with the ESP8266's C library and on a PC.
 *
 * Units: gyr rad/s, acc m/s^2, mag uT (calibrated), dt s. Quaternions (w, x, y, z), sensor to
 * East-North-Up. The Python reference and this core are checked against the same test vectors
 * (firmware/vectors/). */
#ifndef VREE_FUSION_H
#define VREE_FUSION_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Why a sample (or one sensor of it) was not used; the order of vreelab.inertial.SKIP_REASONS.
 * GYR_SATURATED and ACC_SATURATED count samples with an axis at full scale that are still used
 * (as clipped values). */
enum vf_skip_reason {
    VF_SKIP_DT_INVALID, VF_SKIP_DT_JUMP, VF_SKIP_GYR_INVALID, VF_SKIP_GYR_SATURATED,
    VF_SKIP_ACC_INVALID, VF_SKIP_ACC_SATURATED, VF_SKIP_MAG_INVALID,
    VF_SKIP_MAG_SATURATED, VF_SKIP_MAG_DISTURBED, VF_SKIP_Q_NONFINITE, VF_SKIP_COUNT
};

/* vreelab.inertial.MIN_NORM_SQ: a vector with a smaller squared norm has no usable direction. */
#define VF_MIN_NORM_SQ 1e-12f

/* The parameters of vreelab.inertial.ComplementaryParameters (same names and units, same defaults). */
typedef struct {
    double tau_acc_s, tau_mag_s;
    double bias_clip_rad_s, tau_bias_rest_s, tau_bias_motion_slow_s, tau_bias_motion_fast_s, bias_forget_s;
    double rest_gyr_rad_s, rest_acc_m_s2, rest_min_s, tau_rest_s;
    double mag_norm_tolerance, mag_dip_tolerance_rad, tau_mag_current_s, tau_mag_reference_s;
    double mag_min_undisturbed_s, mag_new_field_s, mag_max_rejection_s, mag_rejection_factor;
    double mag_rest_factor;
    double range_margin;
    double max_dt_s, gyr_range_rad_s, acc_range_m_s2, mag_range_ut;
} vf_params;

/* Constants derived once from vf_params (single precision, as the Python float32 mode rounds
 * them; thresholds that Python compares in double are rounded so that the float comparison
 * gives the same answer). */
typedef struct {
    float tau_acc, tau_mag, bias_clip, tau_bias_rest, tau_bias_motion_fast, tau_bias_motion_span, bias_forget;
    float rest_gyr_sq, rest_acc_sq, rest_min, rest_min_ceil, tau_rest;
    float mag_norm_tol, mag_dip_tol, tau_mag_current, tau_mag_reference;
    float mag_min_undisturbed, mag_new_field, mag_max_rejection, mag_rejection_factor, mag_rest_factor;
    float max_dt, max_dt_floor, gyr_range_ceil, acc_range_ceil, mag_range_ceil;
    float gyr_limit, gyr_limit_floor, acc_limit, acc_limit_floor; /* range * range_margin */
} vf_constants;

typedef struct {
    vf_params params;
    vf_constants k;
    float q[4];
    float bias[3];
    float u[3], y[3];              /* two low-pass stages of the accelerometer, ENU, m/s^2 */
    float rest_gyr[3], rest_acc[3];
    float rest_mag[3];             /* low-pass of the magnetometer at the start, sensor frame, uT */
    float rest_time;
    float since_rest;              /* s since the last rest */
    uint32_t rest_count, mag_count, acc_count;
    float mag_norm, mag_dip, ref_norm, ref_dip, cand_norm, cand_dip, cand_time;
    float undisturbed_time, disturbed_time;
    uint8_t started, gyr_started, mag_started, restarted, still_since_start;
    uint32_t skipped[VF_SKIP_COUNT];
} vf_filter;

/* The defaults of vreelab.inertial.ComplementaryParameters. */
void vf_default_params(vf_params *params);
/* Start a filter (params NULL: the defaults). The next valid sample sets the orientation. */
void vf_init(vf_filter *f, const vf_params *params);
void vf_reset(vf_filter *f);
/* One sample; gyr, acc or mag may be NULL (sensor missing). Writes the orientation after the
 * sample to q_out (unit, w >= 0) when q_out is not NULL. */
void vf_update(vf_filter *f, const float *gyr, const float *acc, const float *mag, float dt,
               float q_out[4]);
void vf_quaternion(const vf_filter *f, float q_out[4]);
int vf_at_rest(const vf_filter *f);

/* The thesis' Mahony filter as in Adafruit's AHRS library (vreelab.inertial.MahonyFilter). */
/* Why the Mahony filter skipped a sample (or one sensor of it); vreelab.inertial.MAHONY_SKIP_REASONS. */
enum vf_mahony_skip_reason {
    VF_MAHONY_SKIP_DT_INVALID, VF_MAHONY_SKIP_GYR_INVALID, VF_MAHONY_SKIP_ACC_INVALID,
    VF_MAHONY_SKIP_MAG_INVALID, VF_MAHONY_SKIP_Q_NONFINITE, VF_MAHONY_SKIP_COUNT
};
typedef struct {
    float kp, ki;
    float q[4];                    /* sensor to North-West-Up, the library's frame */
    float integral[3];
    uint8_t started;
    uint32_t skipped[VF_MAHONY_SKIP_COUNT];
} vf_mahony;

/* first_sample 0: start at the identity (the library); 1: from the first acc/mag sample. */
void vf_mahony_init(vf_mahony *m, double kp, double ki, int first_sample);
void vf_mahony_update(vf_mahony *m, const float gyr[3], const float acc[3], const float *mag, float dt,
                      float q_out[4]);
void vf_mahony_quaternion(const vf_mahony *m, float q_out[4]);

/* Sensor-to-ENU quaternion from one accelerometer and (optional) magnetometer sample, in double
 * (vreelab.rotations.orientation_from_vectors; runs once at the start). Returns 0 if acc is unusable. */
int vf_orientation_from_vectors(const float acc[3], const float *mag, double q_out[4]);

/* Hamilton product p * q (w, x, y, z). */
void vf_quat_multiply(const float p[4], const float q[4], float out[4]);

#ifdef __cplusplus
}
#endif

#endif
