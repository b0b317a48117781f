/* An independent C implementation of the thesis rig under the outer PID, eight candidates at
 * a time in the eight lanes of one vector (GCC/Clang vector extensions: one AVX-512 register,
 * or two AVX2 registers), written from the spec (shared/spec/model.md) and not from
 * mrtune's Rust: the 3-DOF body on four mounts (§2), the sixth-order polynomial damper with the
 * tanh branch blend and the linear tail (§3.1), the coil lag (§3.1.7), the force PI (§4.2),
 * the outer PID with its filtered derivative (§4.3), RK4 in the step order of §6.4, and the
 * objective of objectives/thesis_rms_peak.toml (RMS and peak ratios against the passive
 * mount, the current term, the v_lim penalty).
 *
 * It exists to measure mrtune's lane loop against (issue 25): tools/c_lanes.sh times it
 * against tools/prof_batch.rs on the same candidates, and tests/it/c_lanes.rs holds its J to
 * mrtune's evaluator. Without AVX-512, GCC lowers these 64-byte vectors poorly (3.5 ms per
 * candidate-scenario with -march=haswell here, against mrtune's AVX2 copy at 1.5 ms), so the
 * speed comparison means something on AVX-512 only.
 *
 * The rig is configs/rig.toml's default; its numbers are copied below.
 *
 * Build: cc -O3 -march=native -ffp-contract=off pid_lanes.c -lm     (no FMA: as mrtune)
 * Run:   ./a.out CANDIDATES [REPS]   (CANDIDATES: one "kp ki kd" per line)
 * Prints one line per candidate: J, then per scenario rms[3] peak[3] mean_current over_frac;
 * and on stderr the fastest repetition's process CPU time per candidate-scenario.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define L 8
typedef double v8 __attribute__((vector_size(8 * L)));
typedef int64_t m8 __attribute__((vector_size(8 * L)));

static inline v8 splat(double a) { return (v8){a, a, a, a, a, a, a, a}; }
static inline v8 sel(m8 m, v8 a, v8 b) { return (v8)(((m8)a & m) | ((m8)b & ~m)); }
static inline v8 vabs(v8 a) { return (v8)((m8)a & ((m8){0} + INT64_MAX)); }
static inline v8 vmax(v8 a, v8 b) { return sel(a > b, a, b); }

/* ---- rig (configs/rig.toml, spec §5) ---- */
#define ND 4
static const double MX[ND] = {0.3, -0.3, 0.0, 0.0}; /* mount x_i [m] */
static const double MY[ND] = {0.0, 0.0, 0.2, -0.2}; /* mount y_i [m] */
static const double KS = 20000.0, CS = 80.0;
static const double MT = 40.4, ITH = 1.3, IPH = 0.7, MUE = 0.4 * 0.05, UA = 0.08, UB = 0.05;
static const double IMAX = 1.5, ETA = 190.0, AS = 2.0, VLIM = 0.15, CP0 = 168.0, CP1 = 42.0;
static const double PB[7] = {-5.35618, 3.68254e2, 9.87406e2, -1.86671e4,
                             -8.43505e4, 5.15564e5, 2.26188e6};
static const double PC[7] = {4.26603e-2, 1.10746e3, 7.47969e0, -7.38633e4,
                             4.00573e3, 1.83924e6, -2.00075e5};
static const double KPF = 0.005, KIF = 5.0, TAU_D = 0.001;
static const double DT = 1.0e-4, T_END = 3.0, W0 = 1.0, W1 = 3.0;
static const double MAX_DISP = 0.05, MAX_ANG = 0.5;
/* ---- objective (objectives/thesis_rms_peak.toml) ---- */
static const double W_RMS = 1.0, W_PK = 0.5, W_I = 0.2, W_OVER = 10.0;
static const double FREQS[2] = {5.0, 10.0};

/* tanh of eight lanes: sign(x)·(1 − 2/(1 + e^{2|x|})), e^y by Cody–Waite reduction and a
 * degree-13 Taylor polynomial on |r| ≤ ln2/2 (truncation < 2e-17). */
static inline v8 vtanh(v8 x) {
    v8 ax = vabs(x);
    v8 y = 2.0 * ax;
    y = sel(y > 40.0, splat(40.0), y);
    v8 n = y * 1.4426950408889634 + 0.5;
    m8 ni = __builtin_convertvector(n, m8); /* n ≥ 0.5, so truncation is floor */
    n = __builtin_convertvector(ni, v8);
    v8 r = (y - n * 0.693147180559890330187) - n * 5.15906620228383e-14;
    v8 p = splat(1.0 / 6227020800.0);
    p = p * r + 1.0 / 479001600.0;
    p = p * r + 1.0 / 39916800.0;
    p = p * r + 1.0 / 3628800.0;
    p = p * r + 1.0 / 362880.0;
    p = p * r + 1.0 / 40320.0;
    p = p * r + 1.0 / 5040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    v8 two_n = (v8)((ni + 1023) << 52);
    v8 t = 1.0 - 2.0 / (1.0 + p * two_n);
    return (v8)((m8)t | ((m8)x & ((m8){0} + INT64_MIN)));
}

/* The damper force of §3.1 with the branch weight w = tanh(acc/a_s): F_pos(v) = E(v) + O(v)
 * with E the even and O the odd terms, F_neg(v) = −F_pos(−v) = O − E, so the blend
 * ½(F_pos + F_neg) + ½ w (F_pos − F_neg) is O + w E; beyond ±v_lim, the value there plus the
 * tail slope c_post(I). */
typedef struct {
    v8 a[7], cp;
} Coef;

static inline v8 damper(const Coef *c, v8 w, v8 v) {
    v8 vc = sel(v > VLIM, splat(VLIM), sel(v < -VLIM, splat(-VLIM), v));
    v8 u = vc * vc;
    v8 e = ((c->a[6] * u + c->a[4]) * u + c->a[2]) * u + c->a[0];
    v8 o = ((c->a[5] * u + c->a[3]) * u + c->a[1]) * vc;
    return o + w * e + c->cp * (v - vc);
}

/* Body accelerations of §2.4 at state x, excitation fu, dampers on (damped) or off. */
static inline void rhs(const v8 x[6], double fu, const Coef *c, const v8 *w, int damped,
                       v8 acc[3]) {
    v8 fz = splat(fu), mth = splat(UA * fu), mph = splat(UB * fu);
    for (int i = 0; i < ND; i++) {
        v8 zi = x[0] + MX[i] * x[1] + MY[i] * x[2];
        v8 vi = x[3] + MX[i] * x[4] + MY[i] * x[5];
        v8 f = -KS * zi - CS * vi;
        if (damped) f = f - damper(&c[i], w[i], vi);
        fz += f;
        mth += MX[i] * f;
        mph += MY[i] * f;
    }
    acc[0] = fz * (1.0 / MT);
    acc[1] = mth * (1.0 / ITH);
    acc[2] = mph * (1.0 / IPH);
}

typedef struct {
    double rms[3], peak[3], mean_i, over;
    int diverged;
} Met;

/* One scenario for eight candidates (kp, ki, kd per lane); fu holds the excitation at every
 * half step. damped = 0 runs the passive mount. */
static void run8(const double *fu, long nsteps, v8 kp, v8 ki, v8 kd, int damped, Met out[L]) {
    v8 x[6] = {0}, I[ND] = {0}, acc[ND] = {0}, fmeas[ND] = {0}, w[ND] = {0};
    v8 ie[ND] = {0}, dd[ND] = {0}, ep[ND] = {0}, iF[ND] = {0};
    v8 sq[3] = {0}, pk[3] = {0}, isum = {0}, over = {0};
    m8 bad = {0};
    long nwin = 0;
    const double cd = DT / (TAU_D + DT), dte = DT * ETA;
    Coef c[ND];
    for (long k = 0; k < nsteps; k++) {
        if (damped) {
            for (int i = 0; i < ND; i++) {
                /* 1. mount velocity; 2. PID on −acc (previous step's) */
                v8 v = x[3] + MX[i] * x[4] + MY[i] * x[5];
                v8 e = -acc[i];
                ie[i] += e * DT;
                dd[i] += cd * ((e - ep[i]) / DT - dd[i]);
                ep[i] = e;
                v8 fdes = -(kp * e + ki * ie[i] + kd * dd[i]);
                /* 3. force PI (§4.2) */
                m8 feas = fdes * v > 0.0;
                v8 ef = sel(v > 0.0, splat(1.0), splat(-1.0)) * (fdes - fmeas[i]);
                v8 in = iF[i] + ef * DT;
                v8 ic = KPF * ef + KIF * in;
                m8 hi = ic > IMAX;
                in = sel(hi, in - ef * DT, in);
                ic = sel(hi, splat(IMAX), sel(ic < 0.0, splat(0.0), ic));
                in = sel(in < 0.0, splat(0.0), in);
                iF[i] = sel(feas, in, splat(0.0));
                ic = sel(feas, ic, splat(0.0));
                /* 4. coil lag */
                I[i] += dte * (ic - I[i]);
                for (int j = 0; j < 7; j++) c[i].a[j] = PB[j] + PC[j] * I[i];
                c[i].cp = CP0 + CP1 * I[i];
            }
        }
        /* 5. RK4 with I and the branch weights held */
        const double f0 = fu[2 * k], fh = fu[2 * k + 1], f1 = fu[2 * k + 2];
        v8 k1[3], k2[3], k3[3], k4[3], xs[6];
        rhs(x, f0, c, w, damped, k1);
        for (int j = 0; j < 3; j++) {
            xs[j] = x[j] + 0.5 * DT * x[3 + j];
            xs[3 + j] = x[3 + j] + 0.5 * DT * k1[j];
        }
        rhs(xs, fh, c, w, damped, k2);
        v8 d2[3];
        for (int j = 0; j < 3; j++) {
            d2[j] = xs[3 + j];
            xs[j] = x[j] + 0.5 * DT * d2[j];
            xs[3 + j] = x[3 + j] + 0.5 * DT * k2[j];
        }
        rhs(xs, fh, c, w, damped, k3);
        v8 d3[3];
        for (int j = 0; j < 3; j++) {
            d3[j] = xs[3 + j];
            xs[j] = x[j] + DT * d3[j];
            xs[3 + j] = x[3 + j] + DT * k3[j];
        }
        rhs(xs, f1, c, w, damped, k4);
        for (int j = 0; j < 3; j++) {
            v8 d4 = xs[3 + j];
            x[j] += DT / 6.0 * (x[3 + j] + 2.0 * d2[j] + 2.0 * d3[j] + d4);
            x[3 + j] += DT / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
        /* 6. accelerations at the end of the step; 7. new branch weight and measured force */
        v8 a[3];
        rhs(x, f1, c, w, damped, a);
        m8 ov = {0};
        for (int i = 0; i < ND; i++) {
            acc[i] = a[0] + MX[i] * a[1] + MY[i] * a[2];
            if (damped) {
                v8 v = x[3] + MX[i] * x[4] + MY[i] * x[5];
                w[i] = vtanh(acc[i] * (1.0 / AS));
                fmeas[i] = damper(&c[i], w[i], v);
                ov |= vabs(v) > VLIM;
            }
        }
        /* 8. metrics over W0 < t ≤ W1 */
        double t = (double)(k + 1) * DT;
        if (t > W0 && t <= W1) {
            nwin++;
            for (int j = 0; j < 3; j++) {
                sq[j] += a[j] * a[j];
                pk[j] = vmax(pk[j], vabs(a[j]));
            }
            for (int i = 0; i < ND; i++) isum += I[i];
            over += sel(ov, splat(1.0), splat(0.0));
        }
        bad |= (vabs(x[0]) > MAX_DISP) | (vabs(x[1]) > MAX_ANG) | (vabs(x[2]) > MAX_ANG) |
               (x[0] != x[0]);
    }
    for (int l = 0; l < L; l++) {
        for (int j = 0; j < 3; j++) {
            out[l].rms[j] = sqrt(sq[j][l] / nwin);
            out[l].peak[j] = pk[j][l];
        }
        out[l].mean_i = isum[l] / (nwin * (double)ND);
        out[l].over = over[l] / nwin;
        out[l].diverged = bad[l] != 0;
    }
}

/* F_u = M_u e ω² sin ωt (§2.3) at every half step, shared by every group of candidates. */
static void excitation(double *fu, long nsteps, double freq) {
    double om = 2.0 * M_PI * freq, amp = MUE * om * om;
    for (long j = 0; j <= 2 * nsteps; j++) {
        double t = (double)(j / 2) * DT + (j % 2 ? 0.5 * DT : 0.0);
        fu[j] = amp * sin(om * t);
    }
}

static double now_cpu(void) {
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s CANDIDATES [REPS]\n", argv[0]);
        return 2;
    }
    FILE *f = fopen(argv[1], "r");
    if (!f) {
        perror(argv[1]);
        return 2;
    }
    int reps = argc > 2 ? atoi(argv[2]) : 1;
    int n = 0, cap = 64;
    double *g = malloc(3 * sizeof(double) * cap);
    while (fscanf(f, "%lf %lf %lf", &g[3 * n], &g[3 * n + 1], &g[3 * n + 2]) == 3) {
        if (++n == cap) g = realloc(g, 3 * sizeof(double) * (cap *= 2));
    }
    fclose(f);
    int groups = (n + L - 1) / L;
    long nsteps = (long)llround(T_END / DT);
    double *fu = malloc(sizeof(double) * (2 * nsteps + 1));
    Met pass[2], *met = malloc(sizeof(Met) * 2 * groups * L);
    for (int s = 0; s < 2; s++) { /* the passive baselines, outside the timing */
        excitation(fu, nsteps, FREQS[s]);
        Met p[L];
        run8(fu, nsteps, splat(0), splat(0), splat(0), 0, p);
        pass[s] = p[0];
    }
    double best = INFINITY;
    for (int r = 0; r < reps; r++) {
        double t0 = now_cpu();
        for (int s = 0; s < 2; s++) {
            excitation(fu, nsteps, FREQS[s]);
            for (int gi = 0; gi < groups; gi++) {
                v8 kp, ki, kd;
                for (int l = 0; l < L; l++) {
                    int c = gi * L + l < n ? gi * L + l : n - 1; /* padding repeats the last */
                    kp[l] = g[3 * c];
                    ki[l] = g[3 * c + 1];
                    kd[l] = g[3 * c + 2];
                }
                run8(fu, nsteps, kp, ki, kd, 1, &met[(s * groups + gi) * L]);
            }
        }
        double dt = now_cpu() - t0;
        if (dt < best) best = dt;
    }
    for (int c = 0; c < n; c++) {
        double j = 0.0;
        int div = 0;
        for (int s = 0; s < 2; s++) {
            const Met *m = &met[(s * groups) * L + c];
            for (int d = 0; d < 3; d++)
                j += W_RMS * m->rms[d] / pass[s].rms[d] + W_PK * m->peak[d] / pass[s].peak[d];
            j += W_I * m->mean_i / IMAX + W_OVER * m->over;
            div |= m->diverged;
        }
        printf("%.17g", div ? INFINITY : j);
        for (int s = 0; s < 2; s++) {
            const Met *m = &met[(s * groups) * L + c];
            printf(" %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g", m->rms[0], m->rms[1],
                   m->rms[2], m->peak[0], m->peak[1], m->peak[2], m->mean_i, m->over);
        }
        printf("\n");
    }
    fprintf(stderr, "c 8 lanes: %.4f ms per candidate-scenario (fastest of %d, %d candidates, "
                    "2 scenarios, passive baseline excluded)\n",
            best * 1e3 / (2.0 * n), reps, n);
    return 0;
}
