/* One control cycle of fusion_runtime.fusion.core.FusionCore in C: perception, the fuzzy
 * covariances R1..R4, the four controllers, the energy supervisor, the fuser (the DIF or a
 * baseline), the output clip and the optional inverse dynamics, with the state they carry
 * from cycle to cycle. It builds the same CycleRecord and ControllerOutput objects.
 *
 * The Python blocks (perception.py, fuzzy.py, controllers/, supervisor.py,
 * information_filter.py, fusion_methods.py, core.py) stay the reference: every float
 * operation below is theirs, in the same order, so a record is the same bits (build with
 * -ffp-contract=off: no fused multiply-add). Three things need care to stay bit for bit:
 * - math.hypot is not the C library's hypot (the two differ in the last bit for about one
 *   pair in 300): py_hypot below computes what CPython's math.hypot computes, a scaled,
 *   compensated sum of the squares with one Newton correction of the root;
 * - Python's float % takes the sign of the divisor (py_mod);
 * - Python's min(a, b) and max(a, b) keep a unless b is strictly less or greater.
 * The constants derived from the configuration (radians, cosines, the fuzzy tables' cells)
 * come from the Python blocks themselves, so both sides start from the same doubles.
 * tests/fusion/test_cycle_c.py runs both on the same random and recorded inputs and
 * compares every field of every record.
 *
 * Units: mm, mm/s, deg/s for angular rates, rad for angles, s.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "pyfloat.h" /* py_mod: Python's float % */
#include "records.h" /* record_new: the records built without running their __init__ */

#define MAX_DISCS 32
#define N_CTRL 4
#define N_SETS 5
#define RAD_TO_DEG (180.0 / M_PI) /* math.degrees: x * (180 / pi) */

enum { M_DIF, M_WEIGHTED, M_WINNER, M_MEAN, M_PRIORITY };
/* the supervisor's reasons: abrupt:<name>, gradual:<name>, out_of_context:<name>, new_phase */
enum { R_ABRUPT = 0, R_GRADUAL = N_CTRL, R_OUT = 2 * N_CTRL, R_NEW = 3 * N_CTRL, R_COUNT };

/* ------------------------------------------------------------------ Python's float rules */

static double wrap_angle(double a) { return py_mod(a + M_PI, 2.0 * M_PI) - M_PI; }

static double clip(double x, double lo, double hi) { return x < lo ? lo : x > hi ? hi : x; }

/* math.hypot(a, b) of CPython 3.11: the squares of the scaled coordinates as exact
 * double-double values, summed with the carries kept apart, the root corrected once. */
static double py_hypot(double a, double b) {
    double v[2] = {fabs(a), fabs(b)};
    double max = 0.0;
    int nan_seen = 0;
    for (int i = 0; i < 2; i++) {
        nan_seen |= isnan(v[i]);
        if (v[i] > max) max = v[i];
    }
    if (isinf(max)) return max;
    if (nan_seen) return NAN;
    if (max == 0.0) return max;
    int max_e;
    frexp(max, &max_e);
    if (max_e < -1023) { /* subnormal: lift to normal numbers first */
        return DBL_MIN * py_hypot(v[0] / DBL_MIN, v[1] / DBL_MIN);
    }
    const double scale = ldexp(1.0, -max_e);
    double csum = 1.0, frac1 = 0.0, frac2 = 0.0;
    for (int i = 0; i < 2; i++) {
        const double x = v[i] * scale;
        const double hi = x * x, lo = fma(x, x, -hi); /* the exact square */
        const double s = csum + hi;
        frac2 += (csum - s) + hi; /* the sum's lost low part */
        csum = s;
        frac1 += lo;
    }
    double h = sqrt(csum - 1.0 + (frac1 + frac2));
    const double hi = -h * h, lo = fma(-h, h, -hi);
    const double s = csum + hi;
    frac2 += (csum - s) + hi;
    csum = s;
    frac1 += lo;
    const double x = csum - 1.0 + (frac1 + frac2);
    h += x / (2.0 * h);
    return h / scale;
}

/* ------------------------------------------------------------------------- the engine */

typedef struct {
    int n;                               /* discs */
    double x[MAX_DISCS], y[MAX_DISCS];   /* disc positions (mm, robot frame) */
    double c[MAX_DISCS], s[MAX_DISCS];   /* disc axes (cos, sin) */
    int n_dmin, dmin[MAX_DISCS], n_obst, obst[MAX_DISCS];
    int n_left, left[MAX_DISCS], n_right, right[MAX_DISCS];
    int lwall[2], rwall[2];              /* (front, rear) discs */
    double max_range, wall_max_dist, wall_max_angle, cor_max_width, cor_max_diff;
} Perception;

typedef struct {
    int ok;
    double dist, angle;
} Wall;

typedef struct {
    double d_min, d_left, d_right, front_left, front_right;
    Wall wl, wr;
    int corridor;
    double cor_offset, cor_angle;
    int n_echo;
    double ex[MAX_DISCS], ey[MAX_DISCS];
} Percept;

typedef struct {
    double v, w, energy;
    int in_context;
} Command;

typedef struct {
    double ema;
    long count;
} Growth;

typedef struct {
    PyObject_HEAD
    Perception p;
    double bp[N_SETS], t1[N_SETS][N_SETS], t2[N_SETS][N_SETS], t3[N_SETS][N_SETS],
        t4[N_SETS][N_SETS];
    double v_max, w_max, release, handover, reverse_margin;
    double c_e0, c_k, c_v;                              /* corridor */
    double g_k_rho, g_k_a, g_rho0, g_stop, g_cos_full;  /* goal */
    double a_infl, a_half, a_clear, a_slow, a_stop, a_safe, a_k, a_beyond, a_dead; /* avoid */
    double w_d_ref, w_e0, w_k, w_maxd, w_v;             /* wall */
    double scale_v[N_CTRL], scale_w[N_CTRL];
    /* supervisor: settings and state */
    int relative;
    double abrupt_delta, abrupt_ratio, eps, alpha;
    long n_grad;
    int protect;                         /* bit k: never eliminated */
    int has_prev[N_CTRL];
    double prev[N_CTRL];
    Growth growth[N_CTRL], total;
    int sticky, started, pending;
    long phase;
    /* fuser: settings and state */
    int method, memory, order[N_CTRL];
    double q[2], r_half;
    double Y[2], yy[2], xx[2], last[2];
    /* inverse dynamics */
    int inv, inv_has_t;
    double ik, ia, ib, ikp, ikd, inv_t, inv_wd, inv_wd_dot, inv_w;
    /* the records */
    PyObject *record_cls, *output_cls;
    RecordLayout record_lay, output_lay; /* their slots, when both are slotted records */
    int direct;                          /* build them through the slots (else by a call) */
    PyObject *names[N_CTRL];
    PyObject *eliminated[1 << N_CTRL];   /* the eliminated names of each mask, canonical order */
    PyObject *reasons[R_COUNT];
} Engine;

/* A record from ``n`` new references (all released): through its slots with ``lay``, else by
 * calling ``cls``. NULL values mean an error is set. */
static PyObject *build(const RecordLayout *lay, PyObject *cls, PyObject **a, Py_ssize_t n) {
    if (lay != NULL) return record_new(lay, a);
    PyObject *o = NULL;
    int ok = 1;
    for (Py_ssize_t i = 0; i < n; i++) ok = ok && a[i] != NULL;
    if (ok) o = PyObject_Vectorcall(cls, a, (size_t)n, NULL);
    for (Py_ssize_t i = 0; i < n; i++) Py_XDECREF(a[i]);
    return o;
}

/* ----------------------------------------------------------------------- perception */

static double least(const double *r, const int *discs, int n) {
    double best = NAN;
    for (int k = 0; k < n; k++) {
        const double v = r[discs[k]];
        if (v == v && !(v >= best)) best = v;
    }
    return best;
}

static Wall wall_of(const Perception *p, const double *r, const int *pair) {
    Wall out = {0, 0.0, 0.0};
    const int f = pair[0], b = pair[1];
    const double rf = r[f], rr = r[b];
    if (!(isfinite(rf) && isfinite(rr))) return out;
    const double fx = p->x[f] + rf * p->c[f], fy = p->y[f] + rf * p->s[f];
    const double bx = p->x[b] + rr * p->c[b], by = p->y[b] + rr * p->s[b];
    double dx = fx - bx, dy = fy - by;
    if (dx < 0.0) {
        dx = -dx;
        dy = -dy;
    }
    const double norm = py_hypot(dx, dy);
    if (norm <= 0.0) return out;
    const double dist = fabs(bx * dy - by * dx) / norm;
    const double angle = atan2(dy, dx);
    if (dist > p->wall_max_dist || fabs(angle) > p->wall_max_angle) return out;
    out.ok = 1;
    out.dist = dist;
    out.angle = angle;
    return out;
}

static void perceive(const Perception *p, const double *raw, Percept *out) {
    double r[MAX_DISCS];
    for (int i = 0; i < p->n; i++) r[i] = raw[i] >= p->max_range ? INFINITY : raw[i];
    out->d_min = least(r, p->dmin, p->n_dmin);
    out->d_left = least(r, p->left, p->n_left);
    out->d_right = least(r, p->right, p->n_right);
    double fl = NAN, fr = NAN;
    out->n_echo = 0;
    for (int k = 0; k < p->n_obst; k++) {
        const int i = p->obst[k];
        const double v = r[i];
        if (v != v) continue;
        if (p->s[i] >= 0.0) {
            if (!(v >= fl)) fl = v;
        } else if (!(v >= fr)) {
            fr = v;
        }
        if (v < INFINITY) {
            out->ex[out->n_echo] = p->x[i] + v * p->c[i];
            out->ey[out->n_echo] = p->y[i] + v * p->s[i];
            out->n_echo++;
        }
    }
    out->front_left = fl;
    out->front_right = fr;
    out->wl = wall_of(p, r, p->lwall);
    out->wr = wall_of(p, r, p->rwall);
    out->corridor = 0;
    if (out->wl.ok && out->wr.ok) {
        const double width = out->wl.dist + out->wr.dist;
        if (width <= p->cor_max_width && fabs(out->wl.angle - out->wr.angle) <= p->cor_max_diff) {
            out->corridor = 1;
            out->cor_offset = 0.5 * (out->wl.dist - out->wr.dist);
            out->cor_angle = 0.5 * (out->wl.angle + out->wr.angle);
        }
    }
}

/* -------------------------------------------------------------------------- the fuzzy block */

/* memberships(): the non-zero memberships of x as (set, degree) pairs; returns their count */
static int memberships(double x, const double *bp, int *set, double *deg) {
    if (x != x) {
        set[0] = N_SETS - 1;
        deg[0] = 1.0;
        return 1;
    }
    int k = 0;
    while (k < N_SETS && bp[k] < x) k++; /* bisect_left */
    if (k == 0 || k >= N_SETS) {
        set[0] = k == 0 ? 0 : N_SETS - 1;
        deg[0] = 1.0;
        return 1;
    }
    const double lo = bp[k - 1];
    const double up = (x - lo) / (bp[k] - lo);
    if (up >= 1.0) {
        set[0] = k;
        deg[0] = 1.0;
        return 1;
    }
    set[0] = k - 1;
    deg[0] = 1.0 - up;
    set[1] = k;
    deg[1] = up;
    return 2;
}

static int fuzzy(const Engine *e, double d_min, double d_l, double d_r, double *out) {
    int sd[2], sp[2], sm[2];
    double ad[2], ap[2], am[2];
    const int nd = memberships(d_min, e->bp, sd, ad);
    const double prod = d_l * d_r;
    if (prod < 0.0) {
        PyErr_SetString(PyExc_ValueError, "math domain error");
        return -1;
    }
    const int np_ = memberships(prod == prod ? sqrt(prod) : prod, e->bp, sp, ap);
    const int nm = memberships(d_l < d_r || d_r != d_r ? d_l : d_r, e->bp, sm, am);
    double num1 = 0.0, den1 = 0.0;
    for (int i = 0; i < nd; i++) {
        for (int j = 0; j < np_; j++) {
            const double w = ad[i] < ap[j] ? ad[i] : ap[j];
            num1 += w * e->t1[sd[i]][sp[j]];
            den1 += w;
        }
    }
    double n2 = 0.0, n3 = 0.0, n4 = 0.0, den = 0.0;
    for (int i = 0; i < nd; i++) {
        for (int j = 0; j < nm; j++) {
            const double w = ad[i] < am[j] ? ad[i] : am[j];
            n2 += w * e->t2[sd[i]][sm[j]];
            n3 += w * e->t3[sd[i]][sm[j]];
            n4 += w * e->t4[sd[i]][sm[j]];
            den += w;
        }
    }
    out[0] = num1 / den1;
    out[1] = n2 / den;
    out[2] = n3 / den;
    out[3] = n4 / den;
    return 0;
}

/* ------------------------------------------------------------------------ the controllers */

/* math.sin and math.cos refuse an infinite argument */
#define CHECK_TRIG(a)                                                   \
    do {                                                                \
        if (isinf(a)) {                                                 \
            PyErr_SetString(PyExc_ValueError, "math domain error");     \
            return -1;                                                  \
        }                                                               \
    } while (0)

static double line_energy(double err, double e0, double psi) {
    const double x = fabs(err) / e0;
    return x + log1p(exp(-2.0 * x)) - log(2.0) + 1.0 - cos(psi);
}

/* toward_goal(): the sense of a line (rad, relative to the heading) closer to the goal */
static void toward_goal(const Engine *e, double line, double x, double y, double th, double gx,
                        double gy, double *psi, double *off, double *rho) {
    const double dx = gx - x, dy = gy - y;
    const double alpha = wrap_angle(atan2(dy, dx) - th);
    const double fwd = wrap_angle(line), back = wrap_angle(line + M_PI);
    const double off_f = fabs(wrap_angle(alpha - fwd)), off_b = fabs(wrap_angle(alpha - back));
    if (off_b + e->reverse_margin < off_f) {
        *psi = back;
        *off = off_b;
    } else {
        *psi = fwd;
        *off = off_f;
    }
    *rho = py_hypot(dx, dy);
}

static const Command OUT_OF_CONTEXT = {0.0, 0.0, 0.0, 0};

static int corridor(const Engine *e, const Percept *pc, double x, double y, double th, double gx,
                    double gy, Command *out) {
    *out = OUT_OF_CONTEXT;
    if (!pc->corridor) return 0;
    double psi, off, rho;
    toward_goal(e, pc->cor_angle, x, y, th, gx, gy, &psi, &off, &rho);
    if (off > e->release || rho < e->handover) return 0;
    const double q = pc->cor_offset;
    CHECK_TRIG(psi);
    const double c = cos(psi);
    const double v = e->c_v * (c > 0.0 ? c : 0.0);
    const double w = e->c_k * sin(psi) + v * tanh(q / e->c_e0) / e->c_e0;
    out->v = v;
    out->w = clip(w * RAD_TO_DEG, -e->w_max, e->w_max);
    out->energy = line_energy(q, e->c_e0, psi);
    out->in_context = 1;
    return 0;
}

/* GoalController.energy: V = 1/2 ((rho/rho0)^2 + alpha^2) (rho mm, alpha rad) */
static double goal_energy(const Engine *e, double rho, double alpha) {
    const double r = rho / e->g_rho0;
    return 0.5 * (r * r + alpha * alpha);
}

static int goal(const Engine *e, double x, double y, double th, double gx, double gy,
                Command *out) {
    const double dx = gx - x, dy = gy - y;
    const double rho = py_hypot(dx, dy);
    out->in_context = 1;
    if (rho < e->g_stop) {
        out->v = out->w = 0.0;
        out->energy = goal_energy(e, rho, 0.0);
        return 0;
    }
    const double alpha = wrap_angle(atan2(dy, dx) - th);
    CHECK_TRIG(alpha);
    const double c = cos(alpha);
    const double v = e->v_max * tanh(rho / e->g_k_rho) * clip(c / e->g_cos_full, 0.0, 1.0);
    const double w = e->g_k_a * alpha + v * sin(alpha) / rho;
    out->v = v;
    out->w = clip(w * RAD_TO_DEG, -e->w_max, e->w_max);
    out->energy = goal_energy(e, rho, alpha);
    return 0;
}

static int avoid(const Engine *e, const Percept *pc, double x, double y, double th, double gx,
                 double gy, Command *out) {
    *out = OUT_OF_CONTEXT;
    const double dx = gx - x, dy = gy - y;
    const double rho = py_hypot(dx, dy);
    int found = 0;
    double px = 0.0, py = 0.0, best_d = e->a_infl;
    const double limit = rho + e->a_beyond;
    for (int k = 0; k < pc->n_echo; k++) {
        const double ex = pc->ex[k], ey = pc->ey[k];
        if (ex <= 0.0 || fabs(ey) >= e->a_half) continue;
        const double d = py_hypot(ex, ey);
        if (d < best_d && d < limit) {
            found = 1;
            px = ex;
            py = ey;
            best_d = d;
        }
    }
    if (!found) return 0;
    double d = py_hypot(px, py);
    if (1.0 > d) d = 1.0;
    const double phi = atan2(py, px);
    double side;
    if (fabs(py) > e->a_dead) {
        side = py > 0.0 ? 1.0 : -1.0;
    } else {
        const double fl = pc->front_left, fr = pc->front_right;
        if (fl == fr || (fl != fl && fr != fr)) {
            const double a = atan2(dy, dx) - th;
            CHECK_TRIG(a);
            side = sin(a) > 0.0 ? -1.0 : 1.0;
        } else {
            side = !(fl > fr) ? 1.0 : -1.0;
        }
    }
    double ratio = e->a_clear / d;
    if (1.0 < ratio) ratio = 1.0;
    const double delta = asin(ratio);
    double psi = phi - side * delta;
    if (psi * side > 0.0) psi = 0.0;
    const double q = e->a_safe / d;
    out->v = e->v_max * clip((d - e->a_stop) / (e->a_slow - e->a_stop), 0.0, 1.0);
    out->w = clip(e->a_k * psi * RAD_TO_DEG, -e->w_max, e->w_max);
    out->energy = 0.5 * psi * psi * q * q;
    out->in_context = 1;
    return 0;
}

static int wall(const Engine *e, const Percept *pc, double x, double y, double th, double gx,
                double gy, Command *out) {
    *out = OUT_OF_CONTEXT;
    const Wall *best = NULL;
    double side = 0.0;
    if (pc->wl.ok && pc->wl.dist <= e->w_maxd) {
        best = &pc->wl;
        side = 1.0;
    }
    if (pc->wr.ok && pc->wr.dist <= e->w_maxd && (best == NULL || pc->wr.dist < best->dist)) {
        best = &pc->wr;
        side = -1.0;
    }
    if (best == NULL) return 0;
    double psi, off, rho;
    toward_goal(e, best->angle, x, y, th, gx, gy, &psi, &off, &rho);
    if (off > e->release || rho < e->handover) return 0;
    const double err = best->dist - e->w_d_ref;
    CHECK_TRIG(psi);
    const double c = cos(psi);
    const double v = e->w_v * (c > 0.0 ? c : 0.0);
    const double w = e->w_k * sin(psi) + side * v * tanh(err / e->w_e0) / e->w_e0;
    out->v = v;
    out->w = clip(w * RAD_TO_DEG, -e->w_max, e->w_max);
    out->energy = line_energy(err, e->w_e0, psi);
    out->in_context = 1;
    return 0;
}

/* ------------------------------------------------------------------------- the supervisor */

static long feed(Growth *g, double dv, double alpha, double eps, int abrupt) {
    g->ema += alpha * (dv - g->ema);
    g->count = (g->ema > eps && dv > 0.0 && !abrupt) ? g->count + 1 : 0;
    return g->count;
}

static void forget(Engine *e) {
    for (int k = 0; k < N_CTRL; k++) {
        e->has_prev[k] = 0;
        e->growth[k].ema = 0.0;
        e->growth[k].count = 0;
    }
    e->total.ema = 0.0;
    e->total.count = 0;
    e->sticky = 0;
    e->started = 0;
}

typedef struct {
    int changed, eliminated, n_reasons;
    int reasons[R_COUNT];
    double total;
} Decision;

static void supervise(Engine *e, const Command *cmd, Decision *out) {
    long counts[N_CTRL] = {0};
    double dvs[N_CTRL] = {0.0};
    int has_dv = 0, abrupt_any = 0;
    out->n_reasons = 0;
    for (int k = 0; k < N_CTRL; k++) {
        const double v = cmd[k].energy;
        if (!cmd[k].in_context) {
            e->has_prev[k] = 0;
            e->growth[k].ema = 0.0;
            e->growth[k].count = 0;
            continue;
        }
        const int entering = !e->has_prev[k];
        const double base = entering ? 0.0 : e->prev[k];
        const double dv = v - base;
        int abrupt = 0;
        if (e->started) {
            abrupt = e->relative ? (dv > e->eps && dv > e->abrupt_ratio * base)
                                 : dv > e->abrupt_delta;
        }
        if (abrupt) {
            abrupt_any = 1;
            out->reasons[out->n_reasons++] = R_ABRUPT + k;
        }
        if (entering) {
            e->growth[k].ema = 0.0;
            e->growth[k].count = 0;
        } else {
            counts[k] = feed(&e->growth[k], dv, e->alpha, e->eps, abrupt);
            dvs[k] = dv;
            has_dv |= 1 << k;
        }
        e->prev[k] = v;
        e->has_prev[k] = 1;
    }
    e->started = 1;
    if (abrupt_any) {
        e->phase++;
        e->sticky = 0;
        for (int k = 0; k < N_CTRL; k++) {
            e->growth[k].ema = 0.0;
            e->growth[k].count = 0;
        }
        e->total.ema = 0.0;
        e->total.count = 0;
    } else {
        double d_total = 0.0;
        for (int k = 0; k < N_CTRL; k++) {
            if ((has_dv >> k & 1) && !(e->sticky >> k & 1)) d_total += dvs[k];
        }
        if (feed(&e->total, d_total, e->alpha, e->eps, 0) >= e->n_grad) {
            for (int k = 0; k < N_CTRL; k++) {
                const int bit = 1 << k;
                if (counts[k] >= e->n_grad && !(e->protect & bit) && !(e->sticky & bit)) {
                    e->sticky |= bit;
                    out->reasons[out->n_reasons++] = R_GRADUAL + k;
                }
            }
        }
    }
    int elim = e->sticky;
    for (int k = 0; k < N_CTRL; k++) {
        if (!cmd[k].in_context && !(e->protect >> k & 1)) {
            elim |= 1 << k;
            out->reasons[out->n_reasons++] = R_OUT + k;
        }
    }
    double total = 0.0;
    for (int k = 0; k < N_CTRL; k++) {
        if (!(elim >> k & 1) && cmd[k].in_context) total += cmd[k].energy;
    }
    out->changed = abrupt_any || e->pending;
    if (e->pending) {
        out->reasons[out->n_reasons++] = R_NEW;
        e->pending = 0;
    }
    out->eliminated = elim;
    out->total = total;
}

/* ----------------------------------------------------------------------------- the fusers */

/* one channel (ch 0: v, 1: w) of z[k] with covariances r[k] (inf: not active); nan when
 * nothing is active (the held fusers keep their last output then) */
static double fuse_channel(Engine *e, int ch, const double *z, const double *r) {
    switch (e->method) {
    case M_DIF: {
        double Y = 0.0, y = 0.0;
        if (e->memory && e->Y[ch] > 0.0) {
            Y = 1.0 / (1.0 / e->Y[ch] + e->q[ch]);
            y = Y * (e->yy[ch] / e->Y[ch]);
        }
        for (int k = 0; k < N_CTRL; k++) {
            if (r[k] != INFINITY) {
                y += z[k] / r[k];
                Y += 1.0 / r[k];
            }
        }
        if (Y > 0.0) e->xx[ch] = y / Y;
        e->Y[ch] = Y;
        e->yy[ch] = y;
        return e->xx[ch];
    }
    case M_WEIGHTED: {
        double num = 0.0, den = 0.0;
        for (int k = 0; k < N_CTRL; k++) {
            if (r[k] != INFINITY) {
                num += z[k] / r[k];
                den += 1.0 / r[k];
            }
        }
        return den > 0.0 ? num / den : NAN;
    }
    case M_WINNER: {
        double best_r = INFINITY, best = NAN;
        for (int k = 0; k < N_CTRL; k++) {
            if (r[k] < best_r) {
                best_r = r[k];
                best = z[k];
            }
        }
        return best;
    }
    case M_MEAN: {
        double sum = 0.0;
        int n = 0;
        for (int k = 0; k < N_CTRL; k++) {
            if (r[k] != INFINITY) {
                sum += z[k];
                n++;
            }
        }
        return n ? sum / n : NAN;
    }
    default: { /* M_PRIORITY */
        double budget = 1.0, num = 0.0, den = 0.0;
        for (int j = 0; j < N_CTRL; j++) {
            const int k = e->order[j];
            if (r[k] == INFINITY) continue;
            const double strength = 1.0 / (1.0 + r[k] / e->r_half);
            const double a = budget < strength ? budget : strength;
            num += a * z[k];
            den += a;
            budget -= a;
            if (budget <= 0.0) break;
        }
        return den > 0.0 ? num / den : NAN;
    }
    }
}

static double fuse(Engine *e, int ch, const double *z, const double *r) {
    const double out = fuse_channel(e, ch, z, r);
    if (e->method == M_DIF) return out;
    if (out == out) e->last[ch] = out;
    return e->last[ch];
}

/* the inverse-dynamics reference w_r (deg/s) for desired w_d and measured w (eq. 3-5) */
static double inverse_dynamics(Engine *e, double t, double w_d, double w) {
    const double dt = e->inv_has_t ? t - e->inv_t : -1.0;
    double wd_dot = 0.0, wd_ddot = 0.0, w_dot = 0.0;
    if (dt > 0.0) {
        wd_dot = (w_d - e->inv_wd) / dt;
        wd_ddot = (wd_dot - e->inv_wd_dot) / dt;
        w_dot = (w - e->inv_w) / dt;
    }
    const double eta = wd_ddot + e->ikd * (wd_dot - w_dot) + e->ikp * (w_d - w);
    e->inv_has_t = 1;
    e->inv_t = t;
    e->inv_wd = w_d;
    e->inv_wd_dot = wd_dot;
    e->inv_w = w;
    return (eta + e->ia * w_dot + e->ib * w) / e->ik;
}

/* ------------------------------------------------------------------------ the Python type */

static int as_double(PyObject *o, double *out) {
    *out = PyFloat_AsDouble(o);
    return *out == -1.0 && PyErr_Occurred() ? -1 : 0;
}

/* the ranges (mm): a one-dimensional float64 array is read as it lies, any other sequence
 * value by value */
static int read_ranges(PyObject *seq, int n, double *out) {
    Py_buffer view;
    if (PyObject_CheckBuffer(seq) &&
        PyObject_GetBuffer(seq, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) == 0) {
        const int as_is = view.format != NULL && strcmp(view.format, "d") == 0 && view.ndim == 1;
        const Py_ssize_t len = view.len / (Py_ssize_t)sizeof(double);
        if (as_is && len == n) memcpy(out, view.buf, sizeof(double) * (size_t)n);
        PyBuffer_Release(&view);
        if (as_is) {
            if (len == n) return 0;
            PyErr_Format(PyExc_ValueError, "expected %d sonar ranges, got %zd", n, len);
            return -1;
        }
    }
    PyErr_Clear();
    PyObject *fast = PySequence_Fast(seq, "ranges must be a sequence of floats");
    if (fast == NULL) return -1;
    const Py_ssize_t len = PySequence_Fast_GET_SIZE(fast);
    int rc = 0;
    if (len != n) {
        PyErr_Format(PyExc_ValueError, "expected %d sonar ranges, got %zd", n, len);
        rc = -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(fast);
    for (Py_ssize_t i = 0; rc == 0 && i < len; i++) rc = as_double(items[i], &out[i]);
    Py_DECREF(fast);
    return rc;
}

/* step(cycle, t, x, y, th, v, w, ranges, goal_x, goal_y, waypoint) -> CycleRecord
 * (t s; x, y mm; th rad; v mm/s; w deg/s; ranges mm, a float64 array or a sequence;
 * goal mm). t, x, y, th, goal_x, goal_y, cycle and waypoint go into the record as given. */
static PyObject *engine_step(Engine *e, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 11) {
        PyErr_Format(PyExc_TypeError, "step takes 11 arguments, got %zd", nargs);
        return NULL;
    }
    double t, x, y, th, w_meas, gx, gy, ranges[MAX_DISCS];
    if (as_double(args[1], &t) || as_double(args[2], &x) || as_double(args[3], &y) ||
        as_double(args[4], &th) || as_double(args[6], &w_meas) || as_double(args[8], &gx) ||
        as_double(args[9], &gy))
        return NULL;
    if (read_ranges(args[7], e->p.n, ranges)) return NULL;

    Percept pc;
    perceive(&e->p, ranges, &pc);
    double fr[N_CTRL];
    if (fuzzy(e, pc.d_min, pc.d_left, pc.d_right, fr)) return NULL;
    Command cmd[N_CTRL];
    if (corridor(e, &pc, x, y, th, gx, gy, &cmd[0]) || goal(e, x, y, th, gx, gy, &cmd[1]) ||
        avoid(e, &pc, x, y, th, gx, gy, &cmd[2]) || wall(e, &pc, x, y, th, gx, gy, &cmd[3]))
        return NULL;
    Decision dec;
    supervise(e, cmd, &dec);
    double zv[N_CTRL], zw[N_CTRL], rv[N_CTRL], rw[N_CTRL];
    int active[N_CTRL];
    for (int k = 0; k < N_CTRL; k++) {
        active[k] = cmd[k].in_context && !(dec.eliminated >> k & 1);
        rv[k] = active[k] ? fr[k] * e->scale_v[k] : INFINITY;
        rw[k] = active[k] ? fr[k] * e->scale_w[k] : INFINITY;
        zv[k] = cmd[k].v;
        zw[k] = cmd[k].w;
    }
    double v = fuse(e, 0, zv, rv), w = fuse(e, 1, zw, rw);
    v = clip(v, -e->v_max, e->v_max);
    w = clip(w, -e->w_max, e->w_max);
    if (e->inv) w = clip(inverse_dynamics(e, t, w, w_meas), -e->w_max, e->w_max);

    /* the records */
    PyObject *outs = PyTuple_New(N_CTRL), *fuzzy_r = PyTuple_New(N_CTRL);
    PyObject *notes = PyTuple_New(dec.n_reasons);
    PyObject *rec = NULL;
    if (outs == NULL || fuzzy_r == NULL || notes == NULL) goto done;
    for (int i = 0; i < dec.n_reasons; i++) {
        PyObject *s = e->reasons[dec.reasons[i]];
        Py_INCREF(s);
        PyTuple_SET_ITEM(notes, i, s);
    }
    for (int k = 0; k < N_CTRL; k++) {
        PyObject *f = PyFloat_FromDouble(fr[k]);
        if (f == NULL) goto done;
        PyTuple_SET_ITEM(fuzzy_r, k, f);
        PyObject *a[8] = {Py_NewRef(e->names[k]), PyFloat_FromDouble(cmd[k].v),
                          PyFloat_FromDouble(cmd[k].w), PyFloat_FromDouble(cmd[k].energy),
                          PyBool_FromLong(cmd[k].in_context), PyFloat_FromDouble(rv[k]),
                          PyFloat_FromDouble(rw[k]), PyBool_FromLong(active[k])};
        PyObject *o = build(e->direct ? &e->output_lay : NULL, e->output_cls, a, 8);
        if (o == NULL) goto done;
        PyTuple_SET_ITEM(outs, k, o);
    }
    {
        PyObject *d_min = PyFloat_FromDouble(pc.d_min), *d_l = PyFloat_FromDouble(pc.d_left);
        PyObject *d_r = PyFloat_FromDouble(pc.d_right), *fv = PyFloat_FromDouble(v);
        PyObject *fw = PyFloat_FromDouble(w), *tot = PyFloat_FromDouble(dec.total);
        PyObject *phase = PyLong_FromLong(e->phase), *zero = PyFloat_FromDouble(0.0);
        PyObject *a[22] = {Py_NewRef(args[0]), Py_NewRef(args[1]), Py_NewRef(args[2]),
                           Py_NewRef(args[3]), Py_NewRef(args[4]), Py_NewRef(args[8]),
                           Py_NewRef(args[9]), d_min, d_l, d_r, Py_NewRef(fuzzy_r),
                           Py_NewRef(outs), fv, fw, tot, phase,
                           Py_NewRef(dec.changed ? Py_True : Py_False),
                           Py_NewRef(e->eliminated[dec.eliminated]), zero, Py_NewRef(Py_False),
                           Py_NewRef(notes), Py_NewRef(args[10])};
        rec = build(e->direct ? &e->record_lay : NULL, e->record_cls, a, 22);
    }
done:
    Py_XDECREF(outs);
    Py_XDECREF(fuzzy_r);
    Py_XDECREF(notes);
    return rec;
}

static PyObject *engine_reset(Engine *e, PyObject *Py_UNUSED(ignored)) {
    forget(e);
    e->pending = 0;
    e->phase = 0;
    for (int ch = 0; ch < 2; ch++) e->Y[ch] = e->yy[ch] = e->xx[ch] = e->last[ch] = 0.0;
    e->inv_has_t = 0;
    e->inv_wd = e->inv_wd_dot = e->inv_w = 0.0;
    Py_RETURN_NONE;
}

static PyObject *engine_new_phase(Engine *e, PyObject *Py_UNUSED(ignored)) {
    forget(e);
    e->pending = 1;
    e->phase++;
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- reading the parameters */

static PyObject *item(PyObject *params, const char *key) {
    PyObject *v = PyDict_GetItemString(params, key); /* borrowed */
    if (v == NULL) PyErr_Format(PyExc_KeyError, "engine parameter %s missing", key);
    return v;
}

static int get_double(PyObject *params, const char *key, double *out) {
    PyObject *v = item(params, key);
    return v == NULL ? -1 : as_double(v, out);
}

/* a sequence of exactly n floats (n > 0), or of any length up to max (n == 0; *len set) */
static int get_doubles(PyObject *params, const char *key, double *out, int n, int max,
                       int *len) {
    PyObject *v = item(params, key);
    if (v == NULL) return -1;
    PyObject *fast = PySequence_Fast(v, "engine parameter must be a sequence");
    if (fast == NULL) return -1;
    const Py_ssize_t m = PySequence_Fast_GET_SIZE(fast);
    if ((n > 0 && m != n) || m > max) {
        Py_DECREF(fast);
        PyErr_Format(PyExc_ValueError, "engine parameter %s: %zd values", key, m);
        return -1;
    }
    for (Py_ssize_t i = 0; i < m; i++) {
        if (as_double(PySequence_Fast_GET_ITEM(fast, i), &out[i])) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    if (len) *len = (int)m;
    return 0;
}

/* disc numbers (or other small indexes) below ``bound`` */
static int get_indexes(PyObject *params, const char *key, int *out, int n, int bound, int *len) {
    double tmp[MAX_DISCS];
    int m = n;
    if (get_doubles(params, key, tmp, n, MAX_DISCS, &m)) return -1;
    for (int i = 0; i < m; i++) {
        if (!(tmp[i] >= 0.0 && tmp[i] < bound)) {
            PyErr_Format(PyExc_ValueError, "engine parameter %s: index out of range", key);
            return -1;
        }
        out[i] = (int)tmp[i];
    }
    if (len) *len = m;
    return 0;
}

static int get_table(PyObject *params, const char *key, double table[N_SETS][N_SETS]) {
    double flat[N_SETS * N_SETS];
    if (get_doubles(params, key, flat, N_SETS * N_SETS, N_SETS * N_SETS, NULL)) return -1;
    for (int i = 0; i < N_SETS; i++)
        for (int j = 0; j < N_SETS; j++) table[i][j] = flat[i * N_SETS + j];
    return 0;
}

/* the engine's plain float parameters: the key its params dict gives each one under */
#define FIELD(key, member) {key, offsetof(Engine, member)}
static const struct {
    const char *key;
    size_t offset;
} DOUBLES[] = {
    FIELD("max_range", p.max_range), FIELD("wall_max_dist", p.wall_max_dist),
    FIELD("wall_max_angle", p.wall_max_angle), FIELD("corridor_max_width", p.cor_max_width),
    FIELD("corridor_max_diff", p.cor_max_diff),
    FIELD("v_max", v_max), FIELD("w_max", w_max), FIELD("release", release),
    FIELD("handover", handover), FIELD("reverse_margin", reverse_margin),
    FIELD("corridor_e0", c_e0), FIELD("corridor_k", c_k), FIELD("corridor_v", c_v),
    FIELD("goal_k_rho", g_k_rho), FIELD("goal_k_alpha", g_k_a), FIELD("goal_rho0", g_rho0),
    FIELD("goal_stop", g_stop), FIELD("goal_cos_full", g_cos_full),
    FIELD("avoid_influence", a_infl), FIELD("avoid_half_width", a_half),
    FIELD("avoid_clearance", a_clear), FIELD("avoid_slow", a_slow), FIELD("avoid_stop", a_stop),
    FIELD("avoid_safe", a_safe), FIELD("avoid_k", a_k), FIELD("avoid_beyond_goal", a_beyond),
    FIELD("avoid_dead_ahead", a_dead),
    FIELD("wall_d_ref", w_d_ref), FIELD("wall_e0", w_e0), FIELD("wall_k", w_k),
    FIELD("wall_max", w_maxd), FIELD("wall_v", w_v),
    FIELD("abrupt_delta", abrupt_delta), FIELD("abrupt_ratio", abrupt_ratio),
    FIELD("growth_eps", eps), FIELD("lowpass_alpha", alpha),
    FIELD("dif_q_v", q[0]), FIELD("dif_q_w", q[1]), FIELD("priority_r_half", r_half),
    FIELD("inv_k", ik), FIELD("inv_a", ia), FIELD("inv_b", ib), FIELD("inv_kp", ikp),
    FIELD("inv_kd", ikd),
};
#undef FIELD

/* a whole number (a switch, a count, a mask) given as a float, within [lo, hi] */
static int get_whole(PyObject *params, const char *key, long lo, long hi, long *out) {
    double d;
    if (get_double(params, key, &d)) return -1;
    if (!(d >= (double)lo && d <= (double)hi && d == floor(d))) {
        PyErr_Format(PyExc_ValueError, "engine parameter %s out of range", key);
        return -1;
    }
    *out = (long)d;
    return 0;
}

static int read_params(Engine *e, PyObject *params) {
    Perception *p = &e->p;
    if (get_doubles(params, "disc_x", p->x, 0, MAX_DISCS, &p->n) ||
        get_doubles(params, "disc_y", p->y, p->n, MAX_DISCS, NULL) ||
        get_doubles(params, "disc_cos", p->c, p->n, MAX_DISCS, NULL) ||
        get_doubles(params, "disc_sin", p->s, p->n, MAX_DISCS, NULL) ||
        get_indexes(params, "d_min_discs", p->dmin, 0, p->n, &p->n_dmin) ||
        get_indexes(params, "obstacle_discs", p->obst, 0, p->n, &p->n_obst) ||
        get_indexes(params, "left_discs", p->left, 0, p->n, &p->n_left) ||
        get_indexes(params, "right_discs", p->right, 0, p->n, &p->n_right) ||
        get_indexes(params, "left_wall_pair", p->lwall, 2, p->n, NULL) ||
        get_indexes(params, "right_wall_pair", p->rwall, 2, p->n, NULL) ||
        get_doubles(params, "breakpoints", e->bp, N_SETS, N_SETS, NULL) ||
        get_table(params, "table_1", e->t1) || get_table(params, "table_2", e->t2) ||
        get_table(params, "table_3", e->t3) || get_table(params, "table_4", e->t4) ||
        get_doubles(params, "scale_v", e->scale_v, N_CTRL, N_CTRL, NULL) ||
        get_doubles(params, "scale_w", e->scale_w, N_CTRL, N_CTRL, NULL) ||
        get_indexes(params, "priority_order", e->order, N_CTRL, N_CTRL, NULL))
        return -1;
    for (size_t k = 0; k < sizeof(DOUBLES) / sizeof(DOUBLES[0]); k++) {
        if (get_double(params, DOUBLES[k].key, (double *)((char *)e + DOUBLES[k].offset)))
            return -1;
    }
    long relative, n_grad, protect, method, memory, inv;
    if (get_whole(params, "abrupt_relative", 0, 1, &relative) ||
        get_whole(params, "gradual_cycles", 1, LONG_MAX / 2, &n_grad) ||
        get_whole(params, "protected_mask", 0, (1 << N_CTRL) - 1, &protect) ||
        get_whole(params, "method", M_DIF, M_PRIORITY, &method) ||
        get_whole(params, "dif_memory", 0, 1, &memory) ||
        get_whole(params, "inverse_dynamics", 0, 1, &inv))
        return -1;
    e->relative = (int)relative;
    e->n_grad = n_grad;
    e->protect = (int)protect;
    e->method = (int)method;
    e->memory = (int)memory;
    e->inv = (int)inv;
    return 0;
}

/* Engine(params, record_cls, output_cls, names): names are the four controllers' */
static int engine_init(Engine *e, PyObject *args, PyObject *kwds) {
    PyObject *params, *record_cls, *output_cls, *names;
    static char *kwlist[] = {"params", "record_cls", "output_cls", "names", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O!OOO", kwlist, &PyDict_Type, &params,
                                     &record_cls, &output_cls, &names))
        return -1;
    if (read_params(e, params)) return -1;
    PyObject *fast = PySequence_Fast(names, "names must be a sequence");
    if (fast == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != N_CTRL) {
        Py_DECREF(fast);
        PyErr_SetString(PyExc_ValueError, "names: four controller names");
        return -1;
    }
    Py_XSETREF(e->record_cls, Py_NewRef(record_cls));
    Py_XSETREF(e->output_cls, Py_NewRef(output_cls));
    /* the records through their slots when they are slotted dataclasses of the expected
     * fields (CycleRecord, ControllerOutput: no __post_init__); otherwise by calling them */
    record_layout_clear(&e->record_lay);
    record_layout_clear(&e->output_lay);
    e->direct = record_layout(&e->record_lay, record_cls) == 0
                && record_layout(&e->output_lay, output_cls) == 0
                && e->record_lay.n_fields == 22 && e->output_lay.n_fields == 8
                && !PyObject_HasAttrString(record_cls, "__post_init__")
                && !PyObject_HasAttrString(output_cls, "__post_init__");
    if (!e->direct) {
        PyErr_Clear();
        record_layout_clear(&e->record_lay);
        record_layout_clear(&e->output_lay);
    }
    for (int k = 0; k < N_CTRL; k++) {
        PyObject *name = PySequence_Fast_GET_ITEM(fast, k);
        if (!PyUnicode_Check(name)) {
            Py_DECREF(fast);
            PyErr_SetString(PyExc_TypeError, "names: strings");
            return -1;
        }
        Py_XSETREF(e->names[k], Py_NewRef(name));
    }
    Py_DECREF(fast);
    static const char *prefix[3] = {"abrupt:", "gradual:", "out_of_context:"};
    for (int r = 0; r < 3; r++) {
        for (int k = 0; k < N_CTRL; k++) {
            PyObject *s = PyUnicode_FromFormat("%s%U", prefix[r], e->names[k]);
            if (s == NULL) return -1;
            Py_XSETREF(e->reasons[r * N_CTRL + k], s);
        }
    }
    PyObject *np = PyUnicode_FromString("new_phase");
    if (np == NULL) return -1;
    Py_XSETREF(e->reasons[R_NEW], np);
    for (int mask = 0; mask < 1 << N_CTRL; mask++) {
        int count = 0;
        for (int k = 0; k < N_CTRL; k++) count += mask >> k & 1;
        PyObject *tup = PyTuple_New(count);
        if (tup == NULL) return -1;
        for (int k = 0, i = 0; k < N_CTRL; k++) {
            if (mask >> k & 1) PyTuple_SET_ITEM(tup, i++, Py_NewRef(e->names[k]));
        }
        Py_XSETREF(e->eliminated[mask], tup);
    }
    forget(e);
    e->pending = 0;
    e->phase = 0;
    return 0;
}

static int engine_traverse(Engine *e, visitproc visit, void *arg) {
    Py_VISIT(e->record_cls);
    Py_VISIT(e->output_cls);
    Py_VISIT((PyObject *)e->record_lay.type);
    Py_VISIT((PyObject *)e->output_lay.type);
    return 0;
}

static int engine_clear(Engine *e) {
    Py_CLEAR(e->record_cls);
    Py_CLEAR(e->output_cls);
    record_layout_clear(&e->record_lay);
    record_layout_clear(&e->output_lay);
    for (int k = 0; k < N_CTRL; k++) Py_CLEAR(e->names[k]);
    for (int r = 0; r < R_COUNT; r++) Py_CLEAR(e->reasons[r]);
    for (int m = 0; m < 1 << N_CTRL; m++) Py_CLEAR(e->eliminated[m]);
    return 0;
}

static void engine_dealloc(Engine *e) {
    PyObject_GC_UnTrack(e);
    engine_clear(e);
    Py_TYPE(e)->tp_free((PyObject *)e);
}

static PyMethodDef engine_methods[] = {
    {"step", (PyCFunction)(void (*)(void))engine_step, METH_FASTCALL,
     "step(cycle, t, x, y, th, v, w, ranges, goal_x, goal_y, waypoint) -> CycleRecord"},
    {"reset", (PyCFunction)engine_reset, METH_NOARGS,
     "Phase 0, no supervisor history, fresh fuser and inverse dynamics."},
    {"new_phase", (PyCFunction)engine_new_phase, METH_NOARGS,
     "The supervisor's next phase, with no history."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject EngineType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "fusion_runtime.fusion._cycle.Engine",
    .tp_basicsize = sizeof(Engine),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "One control cycle of FusionCore in C, with the state it carries.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)engine_init,
    .tp_dealloc = (destructor)engine_dealloc,
    .tp_traverse = (traverseproc)engine_traverse,
    .tp_clear = (inquiry)engine_clear,
    .tp_methods = engine_methods,
};

static PyObject *hypot_py(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    double a, b;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "hypot takes 2 arguments");
        return NULL;
    }
    if (as_double(args[0], &a) || as_double(args[1], &b)) return NULL;
    return PyFloat_FromDouble(py_hypot(a, b));
}

static PyMethodDef module_methods[] = {
    {"hypot", (PyCFunction)(void (*)(void))hypot_py, METH_FASTCALL,
     "hypot(a, b): the engine's math.hypot (tests compare it with math.hypot)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef cycle_module = {
    PyModuleDef_HEAD_INIT, "_cycle", "One control cycle of FusionCore in C.", -1,
    module_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__cycle(void) {
    if (PyType_Ready(&EngineType) < 0) return NULL;
    PyObject *m = PyModule_Create(&cycle_module);
    if (m == NULL) return NULL;
    if (PyModule_AddObjectRef(m, "Engine", (PyObject *)&EngineType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
