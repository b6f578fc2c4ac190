/* Portable orientation-filter core (see vree_fusion.h). Every expression follows
 * vreelab/inertial/ (complementary.py, mahony.py) in the same order of operations, so that
 * single-precision results agree with the Python float32 mode to rounding. Python compares
 * float32 values with Python floats in float32 (NumPy 2 promotion), and float(x) with Python
 * floats in double; the constants below are rounded to give the same answers. */
#include "vree_fusion.h"

#include <math.h>

#define VF_GRAVITY 9.80665          /* m/s^2, standard gravity */
#define VF_SQRT2 1.41421356237309515 /* math.sqrt(2.0) */

static const float F0 = 0.0f;
static const float F1 = 1.0f;
static const float F2 = 2.0f;
static const float FH = 0.5f;

void vf_default_params(vf_params *p)
{
    const double deg = 3.14159265358979311 / 180.0; /* math.radians */
    p->tau_acc_s = 3.0;
    p->tau_mag_s = 9.0;
    p->bias_clip_rad_s = 4.0 * deg;
    p->tau_bias_rest_s = 2.0;
    p->tau_bias_motion_slow_s = 1000.0;
    p->tau_bias_motion_fast_s = 40.0;
    p->bias_forget_s = 300.0;
    p->rest_gyr_rad_s = 2.0 * deg;
    p->rest_acc_m_s2 = 0.5;
    p->rest_min_s = 1.5;
    p->tau_rest_s = 0.5;
    p->mag_norm_tolerance = 0.1;
    p->mag_dip_tolerance_rad = 10.0 * deg;
    p->tau_mag_current_s = 0.05;
    p->tau_mag_reference_s = 20.0;
    p->mag_min_undisturbed_s = 0.5;
    p->mag_new_field_s = 20.0;
    p->mag_max_rejection_s = 60.0;
    p->mag_rejection_factor = 0.5;
    p->mag_rest_factor = 1.0;
    p->range_margin = 2.0;
    p->max_dt_s = 0.1;
    p->gyr_range_rad_s = 2000.0 * deg;
    p->acc_range_m_s2 = 8.0 * VF_GRAVITY;
    p->mag_range_ut = 1200.0;
}

/* Smallest float >= x: (double)v >= x  <=>  v >= ceil_float(x) for a float v. */
static float ceil_float(double x)
{
    float f = (float)x;
    if ((double)f < x) f = nextafterf(f, INFINITY);
    return f;
}

/* Largest float <= x: (double)v > x  <=>  v > floor_float(x). */
static float floor_float(double x)
{
    float f = (float)x;
    if ((double)f > x) f = nextafterf(f, -INFINITY);
    return f;
}

void vf_reset(vf_filter *f)
{
    int i;
    f->q[0] = F1; f->q[1] = F0; f->q[2] = F0; f->q[3] = F0;
    for (i = 0; i < 3; i++) {
        f->bias[i] = F0; f->u[i] = F0; f->y[i] = F0; f->rest_gyr[i] = F0; f->rest_acc[i] = F0;
        f->rest_mag[i] = F0;
    }
    f->rest_time = F0;
    f->since_rest = 1e6f;  /* never at rest yet: a large number */
    f->rest_count = 0;
    f->mag_norm = F0; f->mag_dip = F0; f->ref_norm = F0; f->ref_dip = F0;
    f->cand_norm = F0; f->cand_dip = F0; f->cand_time = F0;
    f->undisturbed_time = F0; f->disturbed_time = F0;
    f->mag_count = 0;
    f->acc_count = 1;
    f->started = 0; f->gyr_started = 0; f->mag_started = 0;
    f->restarted = 0; f->still_since_start = 1;
    for (i = 0; i < VF_SKIP_COUNT; i++) f->skipped[i] = 0;
}

void vf_init(vf_filter *f, const vf_params *params)
{
    const vf_params *p;
    vf_constants *k = &f->k;
    if (params) f->params = *params; else vf_default_params(&f->params);
    p = &f->params;
    k->tau_acc = (float)p->tau_acc_s;
    k->tau_mag = (float)p->tau_mag_s;
    k->bias_clip = (float)p->bias_clip_rad_s;
    k->tau_bias_rest = (float)p->tau_bias_rest_s;
    k->tau_bias_motion_fast = (float)p->tau_bias_motion_fast_s;
    k->tau_bias_motion_span = (float)(p->tau_bias_motion_slow_s - p->tau_bias_motion_fast_s);
    k->bias_forget = (float)p->bias_forget_s;
    k->rest_gyr_sq = (float)(p->rest_gyr_rad_s * p->rest_gyr_rad_s);
    k->rest_acc_sq = (float)(p->rest_acc_m_s2 * p->rest_acc_m_s2);
    k->rest_min = (float)p->rest_min_s;
    k->rest_min_ceil = ceil_float(p->rest_min_s);   /* at_rest: float(rest_time) >= rest_min_s */
    k->tau_rest = (float)p->tau_rest_s;
    k->mag_norm_tol = (float)p->mag_norm_tolerance;
    k->mag_dip_tol = (float)p->mag_dip_tolerance_rad;
    k->tau_mag_current = (float)p->tau_mag_current_s;
    k->tau_mag_reference = (float)p->tau_mag_reference_s;
    k->mag_min_undisturbed = (float)p->mag_min_undisturbed_s;
    k->mag_new_field = (float)p->mag_new_field_s;
    k->mag_max_rejection = (float)p->mag_max_rejection_s;
    k->mag_rejection_factor = (float)p->mag_rejection_factor;
    k->mag_rest_factor = (float)p->mag_rest_factor;
    k->max_dt = (float)p->max_dt_s;
    k->max_dt_floor = floor_float(p->max_dt_s);      /* float(dt) > max_dt_s */
    k->gyr_range_ceil = ceil_float(p->gyr_range_rad_s); /* abs(float(x)) >= range */
    k->acc_range_ceil = ceil_float(p->acc_range_m_s2);
    k->mag_range_ceil = ceil_float(p->mag_range_ut);
    k->gyr_limit = (float)(p->gyr_range_rad_s * p->range_margin);
    k->gyr_limit_floor = floor_float(p->gyr_range_rad_s * p->range_margin); /* float(x) > limit */
    k->acc_limit = (float)(p->acc_range_m_s2 * p->range_margin);
    k->acc_limit_floor = floor_float(p->acc_range_m_s2 * p->range_margin);
    vf_reset(f);
}

/* All four components finite. */
static int finite_q(const float q[4])
{
    return isfinite(q[0]) && isfinite(q[1]) && isfinite(q[2]) && isfinite(q[3]);
}

/* The filter's state without its parameters and skip counts: what a sample may change. */
typedef struct {
    float q[4], bias[3], u[3], y[3], rest_gyr[3], rest_acc[3], rest_mag[3];
    float rest_time, since_rest, mag_norm, mag_dip, ref_norm, ref_dip, cand_norm, cand_dip, cand_time;
    float undisturbed_time, disturbed_time;
    uint32_t rest_count, mag_count, acc_count;
    uint8_t started, gyr_started, mag_started, restarted, still_since_start;
} vf_saved;

static void copy3(float *to, const float *from) { to[0] = from[0]; to[1] = from[1]; to[2] = from[2]; }

/* save: 1 copies the filter's state to v, 0 copies v back to the filter. */
static void swap_state(vf_filter *f, vf_saved *v, int save)
{
#define VF_MOVE(field) if (save) v->field = f->field; else f->field = v->field
#define VF_MOVE3(field) if (save) copy3(v->field, f->field); else copy3(f->field, v->field)
    VF_MOVE(q[0]); VF_MOVE(q[1]); VF_MOVE(q[2]); VF_MOVE(q[3]);
    VF_MOVE3(bias); VF_MOVE3(u); VF_MOVE3(y); VF_MOVE3(rest_gyr); VF_MOVE3(rest_acc); VF_MOVE3(rest_mag);
    VF_MOVE(rest_time); VF_MOVE(since_rest); VF_MOVE(mag_norm); VF_MOVE(mag_dip); VF_MOVE(ref_norm);
    VF_MOVE(ref_dip); VF_MOVE(cand_norm); VF_MOVE(cand_dip); VF_MOVE(cand_time);
    VF_MOVE(undisturbed_time); VF_MOVE(disturbed_time);
    VF_MOVE(rest_count); VF_MOVE(mag_count); VF_MOVE(acc_count);
    VF_MOVE(started); VF_MOVE(gyr_started); VF_MOVE(mag_started); VF_MOVE(restarted);
    VF_MOVE(still_since_start);
#undef VF_MOVE
#undef VF_MOVE3
}

static int finite3(const float v[3]) { return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]); }

/* Every float of the state finite (the Python kernel's _finite over its state array). */
static int finite_state(const vf_filter *f)
{
    return finite_q(f->q) && finite3(f->bias) && finite3(f->u) && finite3(f->y) && finite3(f->rest_gyr)
           && finite3(f->rest_acc) && finite3(f->rest_mag) && isfinite(f->rest_time) && isfinite(f->since_rest)
           && isfinite(f->mag_norm) && isfinite(f->mag_dip) && isfinite(f->ref_norm) && isfinite(f->ref_dip)
           && isfinite(f->cand_norm) && isfinite(f->cand_dip) && isfinite(f->cand_time)
           && isfinite(f->undisturbed_time) && isfinite(f->disturbed_time);
}

/* Python's min(a, b) and max(a, b): the first argument unless the second is smaller/larger. */
static float pmin(float a, float b) { return b < a ? b : a; }
static float pmax(float a, float b) { return b > a ? b : a; }

/* ComplementaryFilter._valid: 1 and the values in out, or 0 (counted). An axis at full scale is
 * counted; the sample is still used when use_saturated (a clipped gyroscope or accelerometer). */
static int valid3(vf_filter *f, const float *v, float limit_ceil, int invalid, int saturated,
                  int use_saturated, float out[3])
{
    if (!v) return 0;
    if (!(isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]))) {
        f->skipped[invalid]++;
        return 0;
    }
    if (fabsf(v[0]) >= limit_ceil || fabsf(v[1]) >= limit_ceil || fabsf(v[2]) >= limit_ceil) {
        f->skipped[saturated]++;
        if (!use_saturated) return 0;
    }
    out[0] = v[0]; out[1] = v[1]; out[2] = v[2];
    return 1;
}

/* A reading beyond +-(range * range_margin) clipped to it (the kernel's _clip); floor: the largest
 * float not above the limit in double, limit: the limit rounded to float. */
static void clip3(float v[3], float floor_limit, float limit)
{
    int i;
    for (i = 0; i < 3; i++) {
        if (v[i] > floor_limit) v[i] = limit;
        else if (-v[i] > floor_limit) v[i] = -limit;
    }
}

/* v' = q v q* (ComplementaryFilter._rotate). */
static void rotate(const float q[4], float x, float y, float z, float out[3])
{
    const float w = q[0], a = q[1], b = q[2], c = q[3];
    const float tx = F2 * (b * z - c * y);
    const float ty = F2 * (c * x - a * z);
    const float tz = F2 * (a * y - b * x);
    out[0] = x + w * tx + (b * tz - c * ty);
    out[1] = y + w * ty + (c * tx - a * tz);
    out[2] = z + w * tz + (a * ty - b * tx);
}

static void rotate_inverse(const float q[4], float x, float y, float z, float out[3])
{
    const float c[4] = {q[0], -q[1], -q[2], -q[3]};
    rotate(c, x, y, z, out);
}

static void normalized(const float q[4], float out[4])
{
    const float recip = F1 / sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    out[0] = q[0] * recip; out[1] = q[1] * recip; out[2] = q[2] * recip; out[3] = q[3] * recip;
}

/* Apply the world-frame correction c to q and to the low-pass states (ComplementaryFilter._turn). */
static void turn(vf_filter *f, const float c[4])
{
    const float w = c[0], a = c[1], b = c[2], d = c[3];
    const float q0 = f->q[0], q1 = f->q[1], q2 = f->q[2], q3 = f->q[3];
    float q[4], v[3];
    q[0] = w * q0 - a * q1 - b * q2 - d * q3;
    q[1] = w * q1 + a * q0 + b * q3 - d * q2;
    q[2] = w * q2 - a * q3 + b * q0 + d * q1;
    q[3] = w * q3 + a * q2 - b * q1 + d * q0;
    normalized(q, f->q);
    rotate(c, f->u[0], f->u[1], f->u[2], v);
    f->u[0] = v[0]; f->u[1] = v[1]; f->u[2] = v[2];
    rotate(c, f->y[0], f->y[1], f->y[2], v);
    f->y[0] = v[0]; f->y[1] = v[1]; f->y[2] = v[2];
}

/* ---------------------------------------------------------------- start (double, once) */
static double norm3d(const double v[3]) { return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }

static void cross3d(const double a[3], const double b[3], double out[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* quat_from_matrix (Shepperd) followed by quat_normalize, rows of R = east, north, up. */
static void quat_from_matrix_d(const double R[3][3], double q[4])
{
    const double trace = R[0][0] + R[1][1] + R[2][2];
    const double values[4] = {trace, R[0][0], R[1][1], R[2][2]};
    double s, n;
    int i = 0, j;
    for (j = 1; j < 4; j++) if (values[j] > values[i]) i = j;
    if (i == 0) {
        s = 2.0 * sqrt(1.0 + trace);
        q[0] = 0.25 * s; q[1] = (R[2][1] - R[1][2]) / s; q[2] = (R[0][2] - R[2][0]) / s;
        q[3] = (R[1][0] - R[0][1]) / s;
    } else if (i == 1) {
        s = 2.0 * sqrt(1.0 + R[0][0] - R[1][1] - R[2][2]);
        q[0] = (R[2][1] - R[1][2]) / s; q[1] = 0.25 * s; q[2] = (R[0][1] + R[1][0]) / s;
        q[3] = (R[0][2] + R[2][0]) / s;
    } else if (i == 2) {
        s = 2.0 * sqrt(1.0 + R[1][1] - R[0][0] - R[2][2]);
        q[0] = (R[0][2] - R[2][0]) / s; q[1] = (R[0][1] + R[1][0]) / s; q[2] = 0.25 * s;
        q[3] = (R[1][2] + R[2][1]) / s;
    } else {
        s = 2.0 * sqrt(1.0 + R[2][2] - R[0][0] - R[1][1]);
        q[0] = (R[1][0] - R[0][1]) / s; q[1] = (R[0][2] + R[2][0]) / s; q[2] = (R[1][2] + R[2][1]) / s;
        q[3] = 0.25 * s;
    }
    n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (j = 0; j < 4; j++) q[j] = q[j] / n;
    if (q[0] < 0) for (j = 0; j < 4; j++) q[j] = -q[j];
}

int vf_orientation_from_vectors(const float acc[3], const float *mag, double q_out[4])
{
    double up[3], east[3], north[3], m[3], R[3][3], norm;
    int have_east = 0, i;
    for (i = 0; i < 3; i++) up[i] = (double)acc[i];
    norm = norm3d(up);
    if (!isfinite(norm) || norm == 0.0) return 0;
    for (i = 0; i < 3; i++) up[i] = up[i] / norm;
    if (mag) {
        double limit, norm_m;
        for (i = 0; i < 3; i++) m[i] = (double)mag[i];
        cross3d(m, up, east);
        norm_m = norm3d(m);
        limit = 1e-6 * (norm_m > 1e-30 ? norm_m : 1e-30);
        have_east = isfinite(east[0]) && isfinite(east[1]) && isfinite(east[2]) && !(norm3d(east) < limit);
    }
    if (!have_east) {
        /* Heading undefined: the sensor axis least aligned with up is east (first of equals). */
        int k = 0;
        double dot;
        for (i = 1; i < 3; i++) if (fabs(up[i]) < fabs(up[k])) k = i;
        dot = up[k];
        for (i = 0; i < 3; i++) east[i] = (i == k ? 1.0 : 0.0) - up[i] * dot;
    }
    norm = norm3d(east);
    for (i = 0; i < 3; i++) east[i] = east[i] / norm;
    cross3d(up, east, north);
    for (i = 0; i < 3; i++) { R[0][i] = east[i]; R[1][i] = north[i]; R[2][i] = up[i]; }
    quat_from_matrix_d(R, q_out);
    return 1;
}

static void start_mag(vf_filter *f, const float m[3])
{
    float v[3], norm, ratio;
    double clipped;
    rotate(f->q, m[0], m[1], m[2], v);
    norm = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    ratio = v[2] / norm;
    /* max(-1.0, min(1.0, ratio)) with Python floats: the clip happens in double. */
    clipped = ratio < 1.0f ? (double)ratio : 1.0;
    clipped = clipped > -1.0 ? clipped : -1.0;
    f->mag_norm = f->ref_norm = f->cand_norm = norm;
    f->mag_dip = f->ref_dip = f->cand_dip = (float)(-(clipped == (double)ratio ? (double)asinf(ratio)
                                                                                   : asin(clipped)));
    f->undisturbed_time = f->k.mag_min_undisturbed;
    if (!f->mag_started) { f->rest_mag[0] = m[0]; f->rest_mag[1] = m[1]; f->rest_mag[2] = m[2]; }
    f->mag_started = 1;
}

/* Scalar TRIAD in single precision (ComplementaryFilter._from_vectors): rows of the sensor-to-ENU
 * matrix are east = mag x up, north = up x east, up; then Shepperd's method. */
static void from_vectors(const float a[3], const float *m, float q_out[4])
{
    const float r = F1 / sqrtf(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    const float ux = a[0] * r, uy = a[1] * r, uz = a[2] * r;
    float ex = F0, ey = F0, ez = F0, norm_m = F0, norm_e, nx, ny, nz, trace, s, q[4];
    if (m) {
        ex = m[1] * uz - m[2] * uy;
        ey = m[2] * ux - m[0] * uz;
        ez = m[0] * uy - m[1] * ux;
        norm_m = sqrtf(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
    }
    norm_e = sqrtf(ex * ex + ey * ey + ez * ez);
    if (!m || norm_e < 1e-6f * norm_m) {
        /* Heading undefined: the sensor axis least aligned with up, made horizontal, is east. */
        const int i = (fabsf(ux) <= fabsf(uy) && fabsf(ux) <= fabsf(uz)) ? 0 : (fabsf(uy) <= fabsf(uz) ? 1 : 2);
        const float dot = i == 0 ? ux : (i == 1 ? uy : uz);
        ex = (i == 0 ? F1 : F0) - dot * ux;
        ey = (i == 1 ? F1 : F0) - dot * uy;
        ez = (i == 2 ? F1 : F0) - dot * uz;
        norm_e = sqrtf(ex * ex + ey * ey + ez * ez);
    }
    ex = ex / norm_e; ey = ey / norm_e; ez = ez / norm_e;
    nx = uy * ez - uz * ey;
    ny = uz * ex - ux * ez;
    nz = ux * ey - uy * ex;
    /* r00 r01 r02 = ex ey ez; r10 r11 r12 = nx ny nz; r20 r21 r22 = ux uy uz */
    trace = ex + ny + uz;
    if (trace >= ex && trace >= ny && trace >= uz) {
        s = F2 * sqrtf(F1 + trace);
        q[0] = 0.25f * s; q[1] = (uy - nz) / s; q[2] = (ez - ux) / s; q[3] = (nx - ey) / s;
    } else if (ex >= ny && ex >= uz) {
        s = F2 * sqrtf(F1 + ex - ny - uz);
        q[0] = (uy - nz) / s; q[1] = 0.25f * s; q[2] = (ey + nx) / s; q[3] = (ez + ux) / s;
    } else if (ny >= uz) {
        s = F2 * sqrtf(F1 + ny - ex - uz);
        q[0] = (ez - ux) / s; q[1] = (ey + nx) / s; q[2] = 0.25f * s; q[3] = (nz + uy) / s;
    } else {
        s = F2 * sqrtf(F1 + uz - ex - ny);
        q[0] = (nx - ey) / s; q[1] = (ez + ux) / s; q[2] = (nz + uy) / s; q[3] = 0.25f * s;
    }
    if (q[0] < F0) { q[0] = -q[0]; q[1] = -q[1]; q[2] = -q[2]; q[3] = -q[3]; }
    normalized(q, q_out);
}

static void start(vf_filter *f, const float a[3], const float *m)
{
    float e[3];
    int i;
    from_vectors(a, m, f->q);
    rotate(f->q, a[0], a[1], a[2], e);
    for (i = 0; i < 3; i++) { f->u[i] = e[i]; f->y[i] = e[i]; f->rest_acc[i] = a[i]; }
    f->started = 1;
}

/* Still since the start: restart from the averaged samples (ComplementaryFilter._restart). */
static void restart(vf_filter *f, const float rest_gyr[3])
{
    const float acc[3] = {f->rest_acc[0], f->rest_acc[1], f->rest_acc[2]};
    const float mag[3] = {f->rest_mag[0], f->rest_mag[1], f->rest_mag[2]};
    const float bias[3] = {rest_gyr[0], rest_gyr[1], rest_gyr[2]};
    start(f, acc, f->mag_started ? mag : 0);
    if (f->mag_started) {
        start_mag(f, mag);
        f->mag_count = 0;
    }
    f->acc_count = 1;
    f->bias[0] = bias[0]; f->bias[1] = bias[1]; f->bias[2] = bias[2];
    f->rest_count = 0;
    f->restarted = 1;
}

/* Bias from a world-frame correction (rx, ry, rz), rad (ComplementaryFilter._learn_bias). */
static void learn_bias(vf_filter *f, float rx, float ry, float rz)
{
    const vf_constants *K = &f->k;
    const float clip = K->bias_clip;
    float s[3], tau, kb;
    rotate_inverse(f->q, rx, ry, rz, s);
    tau = K->tau_bias_motion_fast + K->tau_bias_motion_span * expf(-f->since_rest / K->bias_forget);
    kb = F1 / tau;
    f->bias[0] = pmax(-clip, pmin(clip, f->bias[0] - kb * s[0]));
    f->bias[1] = pmax(-clip, pmin(clip, f->bias[1] - kb * s[1]));
    f->bias[2] = pmax(-clip, pmin(clip, f->bias[2] - kb * s[2]));
}

/* ---------------------------------------------------------------- per sample */
void vf_quaternion(const vf_filter *f, float q_out[4])
{
    const float s = f->q[0] < 0 ? -1.0f : 1.0f;
    q_out[0] = s * f->q[0]; q_out[1] = s * f->q[1]; q_out[2] = s * f->q[2]; q_out[3] = s * f->q[3];
}

int vf_at_rest(const vf_filter *f) { return f->rest_time >= f->k.rest_min_ceil; }

void vf_update(vf_filter *f, const float *gyr, const float *acc, const float *mag, float dt_in,
               float q_out[4])
{
    const vf_constants *K = &f->k;
    float g[3], a[3], m[3], dt;
    vf_saved previous;
    int has_g, has_a, has_m, jump;

    if (!(isfinite(dt_in) && dt_in > 0.0f)) {
        f->skipped[VF_SKIP_DT_INVALID]++;
        if (q_out) vf_quaternion(f, q_out);
        return;
    }
    jump = dt_in > K->max_dt_floor;
    if (jump) f->skipped[VF_SKIP_DT_JUMP]++;
    dt = jump ? K->max_dt : dt_in;
    has_g = valid3(f, gyr, K->gyr_range_ceil, VF_SKIP_GYR_INVALID, VF_SKIP_GYR_SATURATED, 1, g);
    has_a = valid3(f, acc, K->acc_range_ceil, VF_SKIP_ACC_INVALID, VF_SKIP_ACC_SATURATED, 1, a);
    if (has_g) clip3(g, K->gyr_limit_floor, K->gyr_limit);
    if (has_a) clip3(a, K->acc_limit_floor, K->acc_limit);
    has_m = valid3(f, mag, K->mag_range_ceil, VF_SKIP_MAG_INVALID, VF_SKIP_MAG_SATURATED, 0, m);
    if (has_a && !(a[0] * a[0] + a[1] * a[1] + a[2] * a[2] >= VF_MIN_NORM_SQ)) {
        f->skipped[VF_SKIP_ACC_INVALID]++;
        has_a = 0;
    }
    if (has_m && !(m[0] * m[0] + m[1] * m[1] + m[2] * m[2] >= VF_MIN_NORM_SQ)) {
        f->skipped[VF_SKIP_MAG_INVALID]++;
        has_m = 0;
    }
    if (!f->started) {
        if (has_a) {
            start(f, a, has_m ? m : 0);
            if (has_m) start_mag(f, m);
            if (!finite_state(f)) {
                /* Back to the unstarted state, keeping the counts. */
                uint32_t kept[VF_SKIP_COUNT];
                int i;
                for (i = 0; i < VF_SKIP_COUNT; i++) kept[i] = f->skipped[i];
                vf_reset(f);
                for (i = 0; i < VF_SKIP_COUNT; i++) f->skipped[i] = kept[i];
                f->skipped[VF_SKIP_Q_NONFINITE]++;
            }
        }
        if (q_out) vf_quaternion(f, q_out);
        return;
    }
    swap_state(f, &previous, 1);

    /* 2. strapdown integration */
    if (has_g && !jump) {
        const float wx = g[0] - f->bias[0], wy = g[1] - f->bias[1], wz = g[2] - f->bias[2];
        const float norm = sqrtf(wx * wx + wy * wy + wz * wz);
        const float angle = norm * dt;
        if (angle > 1e-12f) {
            const float s = sinf(FH * angle) / norm;
            const float c = cosf(FH * angle);
            const float rx = wx * s, ry = wy * s, rz = wz * s;
            const float q0 = f->q[0], q1 = f->q[1], q2 = f->q[2], q3 = f->q[3];
            float q[4];
            q[0] = q0 * c - q1 * rx - q2 * ry - q3 * rz;
            q[1] = q0 * rx + q1 * c + q2 * rz - q3 * ry;
            q[2] = q0 * ry - q1 * rz + q2 * c + q3 * rx;
            q[3] = q0 * rz + q1 * ry - q2 * rx + q3 * c;
            normalized(q, f->q);
        }
    }

    /* 3. rest detection and the bias at rest */
    if (has_g && has_a) {
        float k, dg, da, *rg = f->rest_gyr, *ra = f->rest_acc;
        int still;
        if (!f->gyr_started) {
            rg[0] = g[0]; rg[1] = g[1]; rg[2] = g[2];
            f->gyr_started = 1;
        }
        k = pmin(F1, dt / K->tau_rest);
        rg[0] = rg[0] + k * (g[0] - rg[0]);
        ra[0] = ra[0] + k * (a[0] - ra[0]);
        rg[1] = rg[1] + k * (g[1] - rg[1]);
        ra[1] = ra[1] + k * (a[1] - ra[1]);
        rg[2] = rg[2] + k * (g[2] - rg[2]);
        ra[2] = ra[2] + k * (a[2] - ra[2]);
        dg = (g[0] - rg[0]) * (g[0] - rg[0]) + (g[1] - rg[1]) * (g[1] - rg[1]) + (g[2] - rg[2]) * (g[2] - rg[2]);
        da = (a[0] - ra[0]) * (a[0] - ra[0]) + (a[1] - ra[1]) * (a[1] - ra[1]) + (a[2] - ra[2]) * (a[2] - ra[2]);
        still = dg < K->rest_gyr_sq && da < K->rest_acc_sq && fabsf(rg[0]) < K->bias_clip
                && fabsf(rg[1]) < K->bias_clip && fabsf(rg[2]) < K->bias_clip;
        f->rest_time = still ? f->rest_time + dt : F0;
        f->since_rest = f->since_rest + dt;
        f->still_since_start = f->still_since_start && still;
        if (f->rest_time >= K->rest_min) {
            f->since_rest = F0;
            if (f->still_since_start && !f->restarted) {
                /* Still since the start: restart from the averaged samples, dropping what the
                 * unknown bias turned the estimate by before rest was recognised. */
                restart(f, rg);
            }
            f->rest_count++;
            k = pmax(dt / K->tau_bias_rest, F1 / (float)f->rest_count);
            k = pmin(k, F1);
            f->bias[0] = f->bias[0] + k * (rg[0] - f->bias[0]);
            f->bias[1] = f->bias[1] + k * (rg[1] - f->bias[1]);
            f->bias[2] = f->bias[2] + k * (rg[2] - f->bias[2]);
        }
    }

    /* 4. inclination from the accelerometer, low-passed in the inertial frame (every sample:
     * a translation averages out only over all of its samples) */
    if (has_a) {
        float e[3], k, norm_y, *u = f->u, *y = f->y;
        rotate(f->q, a[0], a[1], a[2], e);
        k = pmin(F1, (float)VF_SQRT2 * dt / K->tau_acc);
        f->acc_count++;
        k = pmax(k, F1 / (float)f->acc_count);
        u[0] = u[0] + k * (e[0] - u[0]);
        u[1] = u[1] + k * (e[1] - u[1]);
        u[2] = u[2] + k * (e[2] - u[2]);
        y[0] = y[0] + k * (u[0] - y[0]);
        y[1] = y[1] + k * (u[1] - y[1]);
        y[2] = y[2] + k * (u[2] - y[2]);
        norm_y = sqrtf(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]);
        if (norm_y > 1e-6f) {
            /* Rotation taking y / |y| to up: quaternion (1 + cos, y x up) normalised. */
            const float nx = y[0] / norm_y, ny = y[1] / norm_y, nz = y[2] / norm_y;
            const float c0[4] = {F1 + nz, ny, -nx, F0};
            float c[4];
            normalized(c0, c);
            turn(f, c);
            if (!vf_at_rest(f)) {
                /* The correction's rotation vector (about 2 * vector part) in the world frame. */
                learn_bias(f, F2 * c[1], F2 * c[2], F0);
            }
        }
    }

    /* 5. heading from the magnetometer */
    if (has_m) {
        float v[3], norm_m, dip, k;
        int disturbed;
        if (!f->mag_started) start_mag(f, m);
        if (!f->restarted) {
            const float km = pmin(F1, dt / K->tau_rest);
            float *rm = f->rest_mag;
            rm[0] = rm[0] + km * (m[0] - rm[0]);
            rm[1] = rm[1] + km * (m[1] - rm[1]);
            rm[2] = rm[2] + km * (m[2] - rm[2]);
        }
        rotate(f->q, m[0], m[1], m[2], v);
        norm_m = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        dip = -asinf(pmax(-F1, pmin(F1, v[2] / norm_m)));
        k = pmin(F1, dt / K->tau_mag_current);
        f->mag_norm = f->mag_norm + k * (norm_m - f->mag_norm);
        f->mag_dip = f->mag_dip + k * (dip - f->mag_dip);
        disturbed = fabsf(f->mag_norm - f->ref_norm) > K->mag_norm_tol * f->ref_norm
                    || fabsf(f->mag_dip - f->ref_dip) > K->mag_dip_tol;
        if (disturbed) {
            int steady;
            f->undisturbed_time = F0;
            f->disturbed_time = f->disturbed_time + dt;
            /* A new field that stays steady (e.g. a different room) becomes the reference. */
            steady = fabsf(f->mag_norm - f->cand_norm) <= K->mag_norm_tol * f->cand_norm
                     && fabsf(f->mag_dip - f->cand_dip) <= K->mag_dip_tol;
            if (steady) {
                float kc;
                f->cand_time = f->cand_time + dt;
                kc = dt / pmax(f->cand_time, dt);
                f->cand_norm = f->cand_norm + kc * (f->mag_norm - f->cand_norm);
                f->cand_dip = f->cand_dip + kc * (f->mag_dip - f->cand_dip);
            } else {
                f->cand_norm = f->mag_norm;
                f->cand_dip = f->mag_dip;
                f->cand_time = F0;
            }
            if (f->cand_time >= K->mag_new_field) {
                f->ref_norm = f->cand_norm;
                f->ref_dip = f->cand_dip;
                f->disturbed_time = F0;
                disturbed = 0;
            }
        }
        if (!disturbed) {
            float kr;
            f->undisturbed_time = f->undisturbed_time + dt;
            f->disturbed_time = F0;
            f->cand_time = F0;
            kr = dt / K->tau_mag_reference;
            f->ref_norm = f->ref_norm + kr * (f->mag_norm - f->ref_norm);
            f->ref_dip = f->ref_dip + kr * (f->mag_dip - f->ref_dip);
        }
        k = dt / K->tau_mag;
        if (f->undisturbed_time < K->mag_min_undisturbed) {
            if (f->disturbed_time > K->mag_max_rejection) {
                k = k * K->mag_rejection_factor;
            } else {
                k = F0;
                f->skipped[VF_SKIP_MAG_DISTURBED]++;
            }
        } else {
            /* At rest the gyroscope, its bias just measured, holds the heading better than the
             * magnetometer's noise does. */
            if (vf_at_rest(f)) k = k * K->mag_rest_factor;
            f->mag_count++;
            k = pmax(k, F1 / (float)f->mag_count);
        }
        if (k > F0 && v[0] * v[0] + v[1] * v[1] > 1e-6f * norm_m * norm_m) {
            const float delta = atan2f(v[0], v[1]); /* angle of the horizontal field east of north */
            const float half = FH * pmin(F1, k) * delta;
            const float c[4] = {cosf(half), F0, F0, sinf(half)};
            turn(f, c);
            if (!vf_at_rest(f) && f->undisturbed_time >= K->mag_min_undisturbed
                && (float)f->mag_count * dt > K->tau_mag) {
                learn_bias(f, F0, F0, F2 * sinf(half));
            }
        }
    }
    if (!finite_state(f)) {
        /* A sample whose arithmetic overflowed: the state before it, the skip counts go on (as
         * the Python kernel's step). */
        f->skipped[VF_SKIP_Q_NONFINITE]++;
        swap_state(f, &previous, 0);
    }
    if (q_out) vf_quaternion(f, q_out);
}

/* ---------------------------------------------------------------- Mahony (thesis baseline) */
void vf_mahony_init(vf_mahony *m, double kp, double ki, int first_sample)
{
    int i;
    m->kp = (float)(2.0 * kp);  /* twoKp */
    m->ki = (float)(2.0 * ki);  /* twoKi */
    m->q[0] = F1; m->q[1] = F0; m->q[2] = F0; m->q[3] = F0;
    m->integral[0] = F0; m->integral[1] = F0; m->integral[2] = F0;
    m->started = first_sample ? 0 : 1;
    for (i = 0; i < VF_MAHONY_SKIP_COUNT; i++) m->skipped[i] = 0;
}

void vf_mahony_quaternion(const vf_mahony *m, float q_out[4])
{
    /* ENU = rotation about z by +90 degrees of NWU: q_enu = (c, 0, 0, c) * q_nwu, c = sqrt(1/2). */
    const float c = 0.707106781186547524f;
    const float w = m->q[0], x = m->q[1], y = m->q[2], z = m->q[3];
    q_out[0] = c * (w - z); q_out[1] = c * (x - y); q_out[2] = c * (y + x); q_out[3] = c * (z + w);
}


/* A finite vector with a usable direction (squared norm finite and at least VF_MIN_NORM_SQ). */
static int usable3(const float v[3])
{
    float n2;
    if (!finite3(v)) return 0;
    n2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    return n2 >= VF_MIN_NORM_SQ && isfinite(n2);
}

void vf_mahony_update(vf_mahony *m, const float gyr[3], const float acc[3], const float *mag, float dt,
                      float q_out[4])
{
    float gx, gy, gz, ax = F0, ay = F0, az = F0;
    float mx = F0, my = F0, mz = F0, q0, q1, q2, q3, qa, qb, qc, half, recip, n2, previous_integral[3];
    int use_acc, use_mag;
    if (!(isfinite(dt) && dt > F0)) {
        m->skipped[VF_MAHONY_SKIP_DT_INVALID]++;
        if (q_out) vf_mahony_quaternion(m, q_out);
        return;
    }
    if (!finite3(gyr)) {
        m->skipped[VF_MAHONY_SKIP_GYR_INVALID]++;
        if (q_out) vf_mahony_quaternion(m, q_out);
        return;
    }
    use_acc = usable3(acc);
    if (!use_acc) m->skipped[VF_MAHONY_SKIP_ACC_INVALID]++;
    use_mag = 0;
    if (mag) {
        use_mag = usable3(mag);
        if (!use_mag) m->skipped[VF_MAHONY_SKIP_MAG_INVALID]++;
    }
    if (!m->started) {
        double q[4];
        const double c = 0.707106781186547524;
        if (use_acc && vf_orientation_from_vectors(acc, use_mag ? mag : 0, q)) {
            /* NWU = rotation about z by -90 degrees of ENU. */
            m->q[0] = (float)(c * (q[0] + q[3])); m->q[1] = (float)(c * (q[1] + q[2]));
            m->q[2] = (float)(c * (q[2] - q[1])); m->q[3] = (float)(c * (q[3] - q[0]));
            m->started = 1;
        }
        if (q_out) vf_mahony_quaternion(m, q_out);
        return;
    }
    gx = gyr[0]; gy = gyr[1]; gz = gyr[2];
    if (use_acc) { ax = acc[0]; ay = acc[1]; az = acc[2]; }
    if (use_mag) { mx = mag[0]; my = mag[1]; mz = mag[2]; }
    previous_integral[0] = m->integral[0]; previous_integral[1] = m->integral[1];
    previous_integral[2] = m->integral[2];
    q0 = m->q[0]; q1 = m->q[1]; q2 = m->q[2]; q3 = m->q[3];
    if (use_acc) {
        float hvx, hvy, hvz, ex, ey, ez;
        recip = F1 / sqrtf(ax * ax + ay * ay + az * az);
        ax = ax * recip; ay = ay * recip; az = az * recip;
        /* Estimated direction of gravity (half). */
        hvx = q1 * q3 - q0 * q2;
        hvy = q0 * q1 + q2 * q3;
        hvz = q0 * q0 - FH + q3 * q3;
        ex = ay * hvz - az * hvy;
        ey = az * hvx - ax * hvz;
        ez = ax * hvy - ay * hvx;
        if (use_mag) {
            float q0q1, q0q2, q0q3, q1q1, q1q2, q1q3, q2q2, q2q3, q3q3, hx, hy, bx, bz, hwx, hwy, hwz;
            recip = F1 / sqrtf(mx * mx + my * my + mz * mz);
            mx = mx * recip; my = my * recip; mz = mz * recip;
            q0q1 = q0 * q1; q0q2 = q0 * q2; q0q3 = q0 * q3;
            q1q1 = q1 * q1; q1q2 = q1 * q2; q1q3 = q1 * q3;
            q2q2 = q2 * q2; q2q3 = q2 * q3; q3q3 = q3 * q3;
            hx = F2 * (mx * (FH - q2q2 - q3q3) + my * (q1q2 - q0q3) + mz * (q1q3 + q0q2));
            hy = F2 * (mx * (q1q2 + q0q3) + my * (FH - q1q1 - q3q3) + mz * (q2q3 - q0q1));
            bx = sqrtf(hx * hx + hy * hy);
            bz = F2 * (mx * (q1q3 - q0q2) + my * (q2q3 + q0q1) + mz * (FH - q1q1 - q2q2));
            hwx = bx * (FH - q2q2 - q3q3) + bz * (q1q3 - q0q2);
            hwy = bx * (q1q2 - q0q3) + bz * (q0q1 + q2q3);
            hwz = bx * (q0q2 + q1q3) + bz * (FH - q1q1 - q2q2);
            ex = ex + (my * hwz - mz * hwy);
            ey = ey + (mz * hwx - mx * hwz);
            ez = ez + (mx * hwy - my * hwx);
        }
        if (m->ki > F0) {
            m->integral[0] = m->integral[0] + m->ki * ex * dt;
            m->integral[1] = m->integral[1] + m->ki * ey * dt;
            m->integral[2] = m->integral[2] + m->ki * ez * dt;
            gx = gx + m->integral[0]; gy = gy + m->integral[1]; gz = gz + m->integral[2];
        }
        gx = gx + m->kp * ex; gy = gy + m->kp * ey; gz = gz + m->kp * ez;
    }
    half = FH * dt;
    gx = gx * half; gy = gy * half; gz = gz * half;
    qa = q0; qb = q1; qc = q2;
    q0 = q0 + (-qb * gx - qc * gy - q3 * gz);
    q1 = q1 + (qa * gx + qc * gz - q3 * gy);
    q2 = q2 + (qa * gy - qb * gz + q3 * gx);
    q3 = q3 + (qa * gz + qb * gy - qc * gx);
    n2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3;
    if (n2 >= VF_MIN_NORM_SQ && isfinite(n2)) { /* else no unit quaternion (NaN, or an overflow) */
        recip = F1 / sqrtf(n2);
        m->q[0] = q0 * recip; m->q[1] = q1 * recip; m->q[2] = q2 * recip; m->q[3] = q3 * recip;
    } else {
        /* Keep the previous orientation (MahonyFilter.update does the same). */
        m->skipped[VF_MAHONY_SKIP_Q_NONFINITE]++;
        m->integral[0] = previous_integral[0]; m->integral[1] = previous_integral[1];
        m->integral[2] = previous_integral[2];
    }
    if (q_out) vf_mahony_quaternion(m, q_out);
}

void vf_quat_multiply(const float p[4], const float q[4], float out[4])
{
    out[0] = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3];
    out[1] = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2];
    out[2] = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1];
    out[3] = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0];
}
