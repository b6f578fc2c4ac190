/* Runs the fusion core over a test-vector file and compares with the expected quaternions.
 *
 * usage: vector_harness VECTORS.bin [complementary|mahony]
 *        vector_harness --params   (the core's default parameters as JSON)
 * File (little-endian): 8 bytes "VFVEC001", uint32 rows, uint32 columns (14), then rows of
 * float32: dt, gyr[3], acc[3], mag[3], q_expected[4]. A magnetometer sample of (0, 0, 0) means
 * "no magnetometer" for both filters; a row with dt = -1e30 resets the filter, then its sample
 * runs with dt 0.01 s.
 * Prints one JSON object: steps, max_abs_diff, worst_step, worst_component, skipped, final q. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>

#include "vree_fusion.h"

#ifdef VF_COUNT_OPS
/* Operation counts of vf_update (op_count.h): printed as "ops" per update. */
unsigned long long vf_ops[OP_KINDS];
int vf_ops_active;
#endif

static const char *reasons[VF_SKIP_COUNT] = {
    "dt_invalid", "dt_jump", "gyr_invalid", "gyr_saturated", "acc_invalid", "acc_saturated",
    "mag_invalid", "mag_saturated", "mag_disturbed", "q_nonfinite"};
static const char *mahony_reasons[VF_MAHONY_SKIP_COUNT] = {
    "dt_invalid", "gyr_invalid", "acc_invalid", "mag_invalid", "q_nonfinite"};

int main(int argc, char **argv)
{
    FILE *file;
    char magic[8];
    unsigned int rows = 0, cols = 0, i;
    int mahony;
    float row[14], q[4] = {1, 0, 0, 0};
    double max_diff = 0.0;
    long worst = -1;
    int worst_component = -1, k;
    static vf_filter f;
    unsigned long skipped[VF_SKIP_COUNT] = {0};
    unsigned long mahony_skipped[VF_MAHONY_SKIP_COUNT] = {0};
    vf_mahony m;

    if (argc < 2) {
        fprintf(stderr, "usage: %s VECTORS.bin [complementary|mahony]\n", argv[0]);
        return 2;
    }
    if (strcmp(argv[1], "--params") == 0) {
        vf_params p;
        vf_default_params(&p);
#define FIELD(name) printf("%s\"" #name "\": %.17g", first ? "" : ", ", p.name), first = 0
        {
            int first = 1;
            printf("{");
            FIELD(tau_acc_s); FIELD(tau_mag_s); FIELD(bias_clip_rad_s); FIELD(tau_bias_rest_s);
            FIELD(tau_bias_motion_slow_s); FIELD(tau_bias_motion_fast_s); FIELD(bias_forget_s);
            FIELD(rest_gyr_rad_s); FIELD(rest_acc_m_s2); FIELD(rest_min_s); FIELD(tau_rest_s);
            FIELD(mag_norm_tolerance); FIELD(mag_dip_tolerance_rad);
            FIELD(tau_mag_current_s); FIELD(tau_mag_reference_s); FIELD(mag_min_undisturbed_s);
            FIELD(mag_new_field_s); FIELD(mag_max_rejection_s); FIELD(mag_rejection_factor);
            FIELD(mag_rest_factor); FIELD(range_margin); FIELD(max_dt_s); FIELD(gyr_range_rad_s); FIELD(acc_range_m_s2);
            FIELD(mag_range_ut);
            printf("}\n");
        }
#undef FIELD
        return 0;
    }
    mahony = argc > 2 && strcmp(argv[2], "mahony") == 0;
    file = fopen(argv[1], "rb");
    if (!file || fread(magic, 1, 8, file) != 8 || memcmp(magic, "VFVEC001", 8) != 0
        || fread(&rows, 4, 1, file) != 1 || fread(&cols, 4, 1, file) != 1 || cols != 14) {
        fprintf(stderr, "%s: not a vector file (VFVEC001, 14 columns)\n", argv[1]);
        return 2;
    }
    vf_init(&f, NULL);
    vf_mahony_init(&m, 0.5, 0.0, 0);
    for (i = 0; i < rows; i++) {
        const float *mag;
        if (fread(row, 4, 14, file) != 14) {
            fprintf(stderr, "%s: truncated at row %u\n", argv[1], i);
            return 2;
        }
        mag = (row[7] == 0.0f && row[8] == 0.0f && row[9] == 0.0f) ? NULL : row + 7;
        if (row[0] == -1e30f) {
            for (k = 0; k < VF_SKIP_COUNT; k++) skipped[k] += f.skipped[k];
            for (k = 0; k < VF_MAHONY_SKIP_COUNT; k++) mahony_skipped[k] += m.skipped[k];
            vf_reset(&f);
            vf_mahony_init(&m, 0.5, 0.0, 0);
            row[0] = 0.01f;
        }
        if (mahony) vf_mahony_update(&m, row + 1, row + 4, mag, row[0], q);
        else {
#ifdef VF_COUNT_OPS
            vf_ops_active = 1;
#endif
            vf_update(&f, row + 1, row + 4, mag, row[0], q);
#ifdef VF_COUNT_OPS
            vf_ops_active = 0;
#endif
        }
        for (k = 0; k < 4; k++) {
            const double d = fabs((double)q[k] - (double)row[10 + k]);
            if (!(d <= max_diff)) { max_diff = d; worst = (long)i; worst_component = k; }
        }
    }
    fclose(file);
    for (k = 0; k < VF_SKIP_COUNT; k++) skipped[k] += f.skipped[k];
    for (k = 0; k < VF_MAHONY_SKIP_COUNT; k++) mahony_skipped[k] += m.skipped[k];
    printf("{\"filter\": \"%s\", \"steps\": %u, \"max_abs_diff\": %.9g, \"worst_step\": %ld, "
           "\"worst_component\": %d, \"q_final\": [%.9g, %.9g, %.9g, %.9g], \"skipped\": {",
           mahony ? "mahony" : "complementary", rows, max_diff, worst, worst_component, (double)q[0], (double)q[1], (double)q[2],
           (double)q[3]);
    if (mahony)
        for (k = 0; k < VF_MAHONY_SKIP_COUNT; k++)
            printf("%s\"%s\": %lu", k ? ", " : "", mahony_reasons[k], mahony_skipped[k]);
    else
        for (k = 0; k < VF_SKIP_COUNT; k++) printf("%s\"%s\": %lu", k ? ", " : "", reasons[k], skipped[k]);
    printf("}");
#ifdef VF_COUNT_OPS
    printf(", \"ops_per_update\": {");
    for (k = 0; k < OP_KINDS; k++) printf("%s\"%s\": %.3f", k ? ", " : "", op_names[k], (double)vf_ops[k] / rows);
    printf("}");
#endif
    printf("}\n");
    return 0;
}
