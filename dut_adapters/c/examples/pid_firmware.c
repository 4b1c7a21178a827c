/* pid_firmware.c -- the reference "pid" controller in C, on the pcds-hil C DUT kit.
 *
 * The same law as the Python reference DUT (dut_adapters/reference: calibration.py,
 * filters.py, control/pid.py, control/controllers.py PcdsController without
 * compensators): force F = A1 p1 - A2 p2 (paper eq. 24) from the filtered chamber
 * pressures; a PID on F_ref - F drives the pump; two PIDs hold the chamber pressures at
 * the references that yield F_ref with the other chamber at the tank pressure (Fig. 6).
 * Every number comes from reference_params.h, generated from nominal_params.toml
 * at build time.  Built as an executable with libhil_dut.a, or as a shared library
 * for python -m dut_adapters.launch.sharedlib (it uses nothing of the kit but its header). */
#include <math.h>
#include <stdio.h>

#include "hil_dut.h"
#include "reference_params.h"

static const double PI = 3.14159265358979323846;  /* PI is not ISO C */

typedef struct { double b0, b1, b2, a1, a2, z1, z2; int primed; } biquad;
typedef struct { double kp, ki, kd, dt, a, k_aw, integral, yf, yf_prev; int started; } pid;

static biquad f_p1, f_p2;  /* chamber pressures (the reference also filters the tank's; "pid" never reads it) */
static pid pid_force, pid_p1, pid_p2;
static double p_low_Pa, F_switch_N;

/* 2nd-order Butterworth low pass, bilinear transform with pre-warping: -3 dB at fc (filters.py) */
static void butter2(biquad *f, double fc_Hz, double fs_Hz)
{
    double k = tan(PI * fc_Hz / fs_Hz), norm = 1.0 / (1.0 + sqrt(2.0) * k + k * k);
    *f = (biquad){ k * k * norm, 2.0 * k * k * norm, k * k * norm, 2.0 * (k * k - 1.0) * norm,
                   (1.0 - sqrt(2.0) * k + k * k) * norm, 0.0, 0.0, 0 };
}

static double biquad_step(biquad *f, double x)  /* transposed direct form II, primed on the first sample */
{
    if (!f->primed) {
        double y = (f->b0 + f->b1 + f->b2) / (1.0 + f->a1 + f->a2) * x;
        f->z2 = f->b2 * x - f->a2 * y;
        f->z1 = f->b1 * x - f->a1 * y + f->z2;
        f->primed = 1;
    }
    double y = f->b0 * x + f->z1;
    f->z1 = f->b1 * x - f->a1 * y + f->z2;
    f->z2 = f->b2 * x - f->a2 * y;
    return y;
}

static void pid_init(pid *c, double kp, double ki, double kd, double d_filter_Hz, double dt)
{
    double k_aw = kp > 0.0 ? NOMINAL_CONTROL_AW_GAIN * ki / kp : NOMINAL_CONTROL_AW_GAIN / dt;
    *c = (pid){ kp, ki, kd, dt, exp(-(2.0 * PI * d_filter_Hz) * dt), fmin(k_aw, 1.0 / dt), 0.0, 0.0, 0.0, 0 };
}

static double saturate(double u) { return u != u ? 0.0 : fmax(-NOMINAL_CONTROL_U_MAX_V, fmin(NOMINAL_CONTROL_U_MAX_V, u)); }

/* derivative on the filtered measurement, back-calculation anti-windup (pid.py) */
static double pid_update(pid *c, double ref, double meas)
{
    double e = ref - meas;
    if (!c->started) { c->yf = c->yf_prev = meas; c->started = 1; }
    else { c->yf_prev = c->yf; c->yf = c->a * c->yf + (1.0 - c->a) * meas; }
    double d = (c->yf - c->yf_prev) / c->dt;
    double u = c->kp * e + c->integral - c->kd * d, u_sat = saturate(u);
    c->integral += c->dt * (c->ki * e + c->k_aw * (u_sat - u));
    return u_sat;
}

static double smoothstep(double x) { return x <= 0.0 ? 0.0 : x >= 1.0 ? 1.0 : x * x * (3.0 - 2.0 * x); }

int fw_init(const fw_config *cfg)
{
    double dt = cfg->period_s;
    if (!(dt > 0.0) || !(REFERENCE_FILTER_CUTOFF_HZ < 0.5 / dt)) {
        fprintf(stderr, "pid_firmware: the %g Hz filter needs a period below %g s\n", REFERENCE_FILTER_CUTOFF_HZ,
                0.5 / REFERENCE_FILTER_CUTOFF_HZ);
        return 1;
    }
    butter2(&f_p1, REFERENCE_FILTER_CUTOFF_HZ, 1.0 / dt);
    f_p2 = f_p1;
    pid_init(&pid_force, NOMINAL_CONTROL_PUMP_KP, NOMINAL_CONTROL_PUMP_KI, NOMINAL_CONTROL_PUMP_KD,
             NOMINAL_CONTROL_PUMP_D_FILTER_HZ, dt);
    pid_init(&pid_p1, NOMINAL_CONTROL_VALVE_KP, NOMINAL_CONTROL_VALVE_KI, NOMINAL_CONTROL_VALVE_KD,
             NOMINAL_CONTROL_VALVE_D_FILTER_HZ, dt);
    pid_p2 = pid_p1;
    p_low_Pa = NOMINAL_TANK_P_TANK + NOMINAL_CONTROL_P_LOW_MARGIN_PA;
    F_switch_N = NOMINAL_CONTROL_SWITCH_AT_EQUAL_LOW ? (NOMINAL_CYLINDER_A1 - NOMINAL_CYLINDER_A2) * p_low_Pa : 0.0;
    return 0;
}

int fw_step(const fw_inputs *in, fw_outputs *out)
{
    const double A1 = NOMINAL_CYLINDER_A1, A2 = NOMINAL_CYLINDER_A2, F_ref = in->force_ref_N;
    double p1 = biquad_step(&f_p1, (in->p1_mV - NOMINAL_SENSORS_PRESSURE_OFFSET_MV) / NOMINAL_SENSORS_PRESSURE_GAIN_MV_PER_PA);
    double p2 = biquad_step(&f_p2, (in->p2_mV - NOMINAL_SENSORS_PRESSURE_OFFSET_MV) / NOMINAL_SENSORS_PRESSURE_GAIN_MV_PER_PA);
    /* chamber roles blend over |F_ref - F_switch| < band; A1 p1_ref - A2 p2_ref = F_ref throughout */
    double w = smoothstep(0.5 + (F_ref - F_switch_N) / (2.0 * NOMINAL_CONTROL_BLEND_BAND_N));
    double p1_ref = w * ((F_ref + A2 * p_low_Pa) / A1) + (1.0 - w) * p_low_Pa;
    double p2_ref = (1.0 - w) * ((A1 * p_low_Pa - F_ref) / A2) + w * p_low_Pa;
    out->drive_V = pid_update(&pid_force, F_ref, A1 * p1 - A2 * p2);
    out->valve1_V = pid_update(&pid_p1, p1_ref, p1);
    out->valve2_V = pid_update(&pid_p2, p2_ref, p2);
    return 0;
}

const char *fw_name(void) { return "c-pid"; }
const char *fw_version(void) { return "c-pid-1.0"; }
