/* The ray walk of p2dx_maps.world.World.cast_ray in C: one ray through the segment grid
 * (p2dx_maps.segment_grid), the nearest segment hit and its |cos incidence|; and the body's
 * clearance of World.box_clearance over the same grid.
 *
 * The float operations are those of the Python method, in the same order, so the answers
 * are the same bits: build with -ffp-contract=off (no fused multiply-add), and the grid's
 * tables (segment starts and edges, squared lengths) come from the same numpy arrays the
 * Python walk reads. tests/maps/test_world_index.py compares the two ray by ray. The
 * clearance uses the C library's hypot where the Python method has math.hypot, so it agrees
 * to within rounding rather than to the bit (the same test bounds the difference).
 *
 * Units: mm. Python's max/min on two floats keep the first unless the second is strictly
 * greater/less; the code below does the same, so signed zeros come out as in Python.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    PyObject_HEAD
    double x0, y0, x1, y1, cell, margin, parallel_eps;
    Py_ssize_t ncols, nrows, nseg;
    Py_ssize_t *starts;  /* ncols * nrows + 1 offsets into order */
    Py_ssize_t *order;   /* segment index per bucket entry, ascending within a cell */
    double *ax, *ay, *ex, *ey, *len2;  /* per segment: start, edge vector, |edge|^2 */
    unsigned *seen;      /* per segment: the clearance query that last measured it */
    unsigned query;      /* the current clearance query's number */
} RayGrid;

static void RayGrid_dealloc(RayGrid *self) {
    free(self->starts);
    free(self->order);
    free(self->ax);
    free(self->ay);
    free(self->ex);
    free(self->ey);
    free(self->len2);
    free(self->seen);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Copy a 1-D buffer of n items into fresh memory: doubles ('d'), or (fmt "i") integers of
 * the size of Py_ssize_t, whatever letter the platform gives them ('l', 'q' or 'n'). */
static void *copy_buffer(PyObject *obj, const char *fmt, Py_ssize_t itemsize, Py_ssize_t *n) {
    Py_buffer view;
    if (PyObject_GetBuffer(obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    const char *got = view.format == NULL ? "B" : view.format;
    if (*got == '@' || *got == '=' || *got == '<') got++;
    int ok = fmt[0] == 'i' ? (strcmp(got, "l") == 0 || strcmp(got, "q") == 0 ||
                              strcmp(got, "n") == 0)
                           : strcmp(got, fmt) == 0;
    if (view.ndim != 1 || view.itemsize != itemsize || !ok) {
        PyBuffer_Release(&view);
        PyErr_Format(PyExc_TypeError, "expected a 1-D contiguous array of format '%s'", fmt);
        return NULL;
    }
    *n = view.shape[0];
    void *out = malloc(view.len > 0 ? (size_t)view.len : 1);
    if (out == NULL) {
        PyBuffer_Release(&view);
        PyErr_NoMemory();
        return NULL;
    }
    memcpy(out, view.buf, (size_t)view.len);
    PyBuffer_Release(&view);
    return out;
}

static int RayGrid_init(RayGrid *self, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"x0", "y0", "x1", "y1", "cell_mm", "ncols", "nrows", "margin_mm",
                             "parallel_eps", "starts", "order", "ax", "ay", "ex", "ey", "len2",
                             NULL};
    PyObject *starts, *order, *ax, *ay, *ex, *ey, *len2;
    double **tables[] = {&self->ax, &self->ay, &self->ex, &self->ey, &self->len2};
    for (int k = 0; k < 5; k++) {  /* __init__ called again: let go of the old tables */
        free(*tables[k]);
        *tables[k] = NULL;
    }
    free(self->starts);
    free(self->order);
    free(self->seen);
    self->starts = self->order = NULL;
    self->seen = NULL;
    self->query = 0;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "dddddnnddOOOOOOO", kwlist, &self->x0,
                                     &self->y0, &self->x1, &self->y1, &self->cell,
                                     &self->ncols, &self->nrows, &self->margin,
                                     &self->parallel_eps, &starts, &order, &ax, &ay, &ex, &ey,
                                     &len2))
        return -1;
    Py_ssize_t n_starts, n_order, n[5];
    if (!(self->starts = copy_buffer(starts, "i", sizeof(Py_ssize_t), &n_starts))) return -1;
    if (!(self->order = copy_buffer(order, "i", sizeof(Py_ssize_t), &n_order))) return -1;
    if (!(self->ax = copy_buffer(ax, "d", sizeof(double), &n[0]))) return -1;
    if (!(self->ay = copy_buffer(ay, "d", sizeof(double), &n[1]))) return -1;
    if (!(self->ex = copy_buffer(ex, "d", sizeof(double), &n[2]))) return -1;
    if (!(self->ey = copy_buffer(ey, "d", sizeof(double), &n[3]))) return -1;
    if (!(self->len2 = copy_buffer(len2, "d", sizeof(double), &n[4]))) return -1;
    self->nseg = n[0];
    for (int k = 1; k < 5; k++) {
        if (n[k] != self->nseg) {
            PyErr_SetString(PyExc_ValueError, "segment tables of different lengths");
            return -1;
        }
    }
    if (self->ncols <= 0 || self->nrows <= 0 || n_starts != self->ncols * self->nrows + 1) {
        PyErr_SetString(PyExc_ValueError, "starts must hold ncols * nrows + 1 offsets");
        return -1;
    }
    for (Py_ssize_t k = 0; k < n_starts; k++) {
        if (self->starts[k] < 0 || self->starts[k] > n_order ||
            (k > 0 && self->starts[k] < self->starts[k - 1])) {
            PyErr_SetString(PyExc_ValueError, "starts must rise from 0 to len(order)");
            return -1;
        }
    }
    for (Py_ssize_t k = 0; k < n_order; k++) {
        if (self->order[k] < 0 || self->order[k] >= self->nseg) {
            PyErr_SetString(PyExc_ValueError, "order holds an index outside the segments");
            return -1;
        }
    }
    self->seen = calloc(self->nseg > 0 ? (size_t)self->nseg : 1, sizeof(unsigned));
    if (self->seen == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

/* The `want` float arguments of a fast call into out[]; -1 with a TypeError (`usage`) when
 * there are not that many or one is not a number. */
static int float_args(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want, double *out,
                      const char *usage) {
    if (nargs != want) {
        PyErr_SetString(PyExc_TypeError, usage);
        return -1;
    }
    for (Py_ssize_t k = 0; k < want; k++) {
        out[k] = PyFloat_AsDouble(args[k]);
        if (out[k] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

/* One ray from (ox, oy) along the unit vector (dx, dy): *dist (mm, inf on a miss) and
 * *cos_inc (|cos incidence|, 0 on a miss), as World.cast_ray gives them. */
static void cast_one(const RayGrid *self, double ox, double oy, double dx, double dy,
                     double max_range, double *dist, double *cos_inc) {
    const double cs = self->cell;
    *dist = INFINITY;
    *cos_inc = 0.0;

    /* SegmentGrid.ray_walk: clip the ray to the grid's box */
    double t0 = 0.0, t1 = max_range;
    const double os[2] = {ox, oy}, ds[2] = {dx, dy};
    const double los[2] = {self->x0, self->y0}, his[2] = {self->x1, self->y1};
    for (int a = 0; a < 2; a++) {
        const double o = os[a], d = ds[a], lo = los[a], hi = his[a];
        if (d == 0.0) {
            if (!(lo <= o && o <= hi)) return;
            continue;
        }
        double ta = (lo - o) / d, tb = (hi - o) / d;
        if (ta > tb) {
            double tmp = ta;
            ta = tb;
            tb = tmp;
        }
        if (ta > t0) t0 = ta;
        if (tb < t1) t1 = tb;
    }
    if (t0 > t1) return;
    const double px = ox + t0 * dx, py = oy + t0 * dy;
    Py_ssize_t col = (Py_ssize_t)floor((px - self->x0) / cs);
    Py_ssize_t row = (Py_ssize_t)floor((py - self->y0) / cs);
    if (col < 0) col = 0;
    if (col > self->ncols - 1) col = self->ncols - 1;
    if (row < 0) row = 0;
    if (row > self->nrows - 1) row = self->nrows - 1;
    double next_x = dx != 0.0 ? (self->x0 + (double)(col + (dx > 0.0)) * cs - ox) / dx : INFINITY;
    double next_y = dy != 0.0 ? (self->y0 + (double)(row + (dy > 0.0)) * cs - oy) / dy : INFINITY;
    const double delta_x = dx != 0.0 ? cs / fabs(dx) : INFINITY;
    const double delta_y = dy != 0.0 ? cs / fabs(dy) : INFINITY;
    const double t_end = t1;

    /* World.cast_ray: test each walked cell's segments, nearest hit wins, first listed on ties */
    const Py_ssize_t step_c = dx > 0.0 ? 1 : -1, step_r = dy > 0.0 ? 1 : -1;
    double best = INFINITY, best_den = 0.0;
    Py_ssize_t best_i = -1;
    for (;;) {
        const Py_ssize_t key = row * self->ncols + col;
        for (Py_ssize_t e = self->starts[key]; e < self->starts[key + 1]; e++) {
            const Py_ssize_t i = self->order[e];
            const double ex = self->ex[i], ey = self->ey[i];
            const double den = dx * ey - dy * ex;
            if (!(fabs(den) > self->parallel_eps)) continue;
            const double wx = self->ax[i] - ox, wy = self->ay[i] - oy;
            const double t = (wx * ey - wy * ex) / den;
            if (t < 0.0 || t > best || (t == best && i > best_i)) continue;
            const double u = (wx * dy - wy * dx) / den;
            if (0.0 <= u && u <= 1.0) {
                best = t;
                best_i = i;
                best_den = den;
            }
        }
        const double leave = next_x < next_y ? next_x : next_y;
        if (best < leave - self->margin || leave >= t_end) break;
        if (next_x < next_y) {
            col += step_c;
            next_x += delta_x;
            if (!(0 <= col && col < self->ncols)) break;
        } else {
            row += step_r;
            next_y += delta_y;
            if (!(0 <= row && row < self->nrows)) break;
        }
    }
    if (best <= max_range) {
        *dist = best;
        *cos_inc = fabs(best_den) / sqrt(self->len2[best_i]);
    }
}

static PyObject *RayGrid_cast(RayGrid *self, PyObject *const *args, Py_ssize_t nargs) {
    double v[5], dist, cos_inc;
    if (float_args(args, nargs, 5, v, "cast(ox, oy, dx, dy, max_range) takes 5 floats") < 0)
        return NULL;
    cast_one(self, v[0], v[1], v[2], v[3], v[4], &dist, &cos_inc);
    return Py_BuildValue("(dd)", dist, cos_inc);
}

/* sonar(x, y, th, mounts, discs, max_range, min_range) -> [range mm per disc]: the readings
 * of SonarArray.measure without noise, losses or a cone (one ray along each disc's axis) with
 * the robot at (x, y, th) (mm, mm, rad); mounts[d] = (x mm, y mm, heading rad) of disc d in the
 * robot frame. A miss reads max_range; a hit is clamped to [min_range, max_range] as Python's
 * min(max(r, min_range), max_range) clamps it. The same float operations as that loop. */
static PyObject *RayGrid_sonar(RayGrid *self, PyObject *const *args, Py_ssize_t nargs) {
    static const char usage[] = "sonar(x, y, th, mounts, discs, max_range, min_range)";
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, usage);
        return NULL;
    }
    double v[3], max_range, lo;
    for (int k = 0; k < 3; k++) {
        v[k] = PyFloat_AsDouble(args[k]);
        if (v[k] == -1.0 && PyErr_Occurred()) return NULL;
    }
    max_range = PyFloat_AsDouble(args[5]);
    if (max_range == -1.0 && PyErr_Occurred()) return NULL;
    lo = PyFloat_AsDouble(args[6]);
    if (lo == -1.0 && PyErr_Occurred()) return NULL;
    PyObject *mounts = args[3], *discs = args[4];
    if (!PyList_Check(mounts) || !PyList_Check(discs)) {
        PyErr_SetString(PyExc_TypeError, "sonar: mounts and discs must be lists");
        return NULL;
    }
    const double x = v[0], y = v[1], th = v[2];
    const double c = cos(th), s = sin(th);
    const Py_ssize_t n = PyList_GET_SIZE(discs), n_mounts = PyList_GET_SIZE(mounts);
    PyObject *out = PyList_New(n);
    if (out == NULL) return NULL;
    for (Py_ssize_t k = 0; k < n; k++) {
        const Py_ssize_t d = PyLong_AsSsize_t(PyList_GET_ITEM(discs, k));
        if (d == -1 && PyErr_Occurred()) goto fail;
        if (d < 0 || d >= n_mounts) {
            PyErr_SetString(PyExc_IndexError, "sonar: disc out of range");
            goto fail;
        }
        PyObject *m = PyList_GET_ITEM(mounts, d);
        if (!PyTuple_Check(m) || PyTuple_GET_SIZE(m) != 3) {
            PyErr_SetString(PyExc_TypeError, "sonar: a mount is a tuple (x, y, heading)");
            goto fail;
        }
        const double px = PyFloat_AsDouble(PyTuple_GET_ITEM(m, 0));
        const double py = PyFloat_AsDouble(PyTuple_GET_ITEM(m, 1));
        const double mount = PyFloat_AsDouble(PyTuple_GET_ITEM(m, 2));
        if (PyErr_Occurred()) goto fail;
        const double ox = x + c * px - s * py, oy = y + s * px + c * py;
        const double a = th + mount + 0.0; /* the heading plus the axis' zero offset */
        double r, cos_inc;
        cast_one(self, ox, oy, cos(a), sin(a), max_range, &r, &cos_inc);
        if (r != INFINITY) {
            if (lo > r) r = lo;
            if (max_range < r) r = max_range;
        } else {
            r = max_range;
        }
        PyObject *f = PyFloat_FromDouble(r);
        if (f == NULL) goto fail;
        PyList_SET_ITEM(out, k, f);
    }
    return out;
fail:
    Py_DECREF(out);
    return NULL;
}


/* Distance (mm) from the point (px, py) to segment i: World.distances_to's formula. */
static double point_distance(const RayGrid *g, Py_ssize_t i, double px, double py) {
    const double rx = px - g->ax[i], ry = py - g->ay[i];
    double t = (rx * g->ex[i] + ry * g->ey[i]) / g->len2[i];
    t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
    const double gx = rx - t * g->ex[i], gy = ry - t * g->ey[i];
    return sqrt(gx * gx + gy * gy);
}

/* World._collides_box_few for one segment: slab clipping in the body frame. */
static int touches_box(const RayGrid *g, Py_ssize_t i, double x, double y, double c, double s,
                       double front, double rear, double half_width) {
    const double ax = g->ax[i] - x, ay = g->ay[i] - y, ex = g->ex[i], ey = g->ey[i];
    const double p[2] = {c * ax + s * ay, -s * ax + c * ay};
    const double d[2] = {c * ex + s * ey, -s * ex + c * ey};
    const double lo[2] = {-rear, -half_width}, hi[2] = {front, half_width};
    double t0 = 0.0, t1 = 1.0;
    for (int a = 0; a < 2; a++) {
        if (fabs(d[a]) < g->parallel_eps) {
            if (p[a] < lo[a] || p[a] > hi[a]) t1 = -1.0;
            continue;
        }
        const double ta = (lo[a] - p[a]) / d[a], tb = (hi[a] - p[a]) / d[a];
        const double mn = ta < tb ? ta : tb, mx = ta > tb ? ta : tb;
        if (mn > t0) t0 = mn;
        if (mx < t1) t1 = mx;
    }
    return t0 <= t1;
}

/* World._box_distance_few for one segment that does not meet the body: its ends against the
 * axis-aligned body (body frame), the body's corners (world frame) against it. */
static double box_distance(const RayGrid *g, Py_ssize_t i, double x, double y, double c,
                           double s, double front, double rear, double half_width,
                           const double cx[4], const double cy[4]) {
    const double px = g->ax[i] - x, py = g->ay[i] - y;
    const double qx[2] = {px, px + g->ex[i]}, qy[2] = {py, py + g->ey[i]};
    double best = INFINITY;
    for (int k = 0; k < 2; k++) {
        const double bx = c * qx[k] + s * qy[k], by = -s * qx[k] + c * qy[k];
        const double dx = -rear - bx > bx - front ? -rear - bx : bx - front;
        const double dy = fabs(by) - half_width;
        const double d = hypot(dx > 0.0 ? dx : 0.0, dy > 0.0 ? dy : 0.0);
        if (d < best) best = d;
    }
    for (int k = 0; k < 4; k++) {
        const double d = point_distance(g, i, cx[k], cy[k]);
        if (d < best) best = d;
    }
    return best;
}

/* One clearance query: the body's pose and size (mm, rad), its corners in the world frame,
 * how far to look, and the query's stamp. */
typedef struct {
    double x, y, c, s, front, rear, half_width, half_diag, reach;
    double cx[4], cy[4];
    unsigned q;
} ClearanceQuery;

/* Measure the segments of cell `key` not measured yet in this query into *best; 1 when one
 * of them meets the body. */
static int clearance_cell(RayGrid *g, const ClearanceQuery *b, Py_ssize_t key, double *best) {
    for (Py_ssize_t e = g->starts[key]; e < g->starts[key + 1]; e++) {
        const Py_ssize_t i = g->order[e];
        if (g->seen[i] == b->q) continue;
        g->seen[i] = b->q;
        const double dc = point_distance(g, i, b->x, b->y);
        if (!(dc < b->reach)) continue;
        if (dc <= b->half_diag + g->margin &&
            touches_box(g, i, b->x, b->y, b->c, b->s, b->front, b->rear, b->half_width))
            return 1;
        /* the body is at least dc - half_diag from the segment: skip it when that is
         * already beyond the best (by more than rounding could hide) */
        if (dc - b->half_diag - g->margin > *best) continue;
        const double d = box_distance(g, i, b->x, b->y, b->c, b->s, b->front, b->rear,
                                      b->half_width, b->cx, b->cy);
        if (d < *best) *best = d;
    }
    return 0;
}

/* World.box_clearance: the least distance (mm) from the body [-rear, front] x [-half_width,
 * half_width] at (x, y, theta) to the segments passing within `reach` mm of (x, y); 0 when one
 * meets the body, inf when none is that near. The cells are visited in square rings around
 * the body's centre; once every segment still unseen is provably farther than the best so far
 * (the rings cover a disc of radius `cover` around the centre, and a segment beyond it is at
 * least cover - half_diag from the body), or the disc holds all of `reach`, the best is the
 * answer. The minimum is the one the Python method finds; its pruning differs, not its set. */
static PyObject *RayGrid_clearance(RayGrid *self, PyObject *const *args, Py_ssize_t nargs) {
    double v[8];
    if (float_args(args, nargs, 8, v,
                   "clearance(x, y, theta, front, rear, half_width, half_diag, reach) "
                   "takes 8 floats") < 0)
        return NULL;
    const double x = v[0], y = v[1], theta = v[2], front = v[3], rear = v[4];
    const double half_width = v[5], half_diag = v[6], reach = v[7];
    const double c = cos(theta), s = sin(theta), cs = self->cell;
    const double us[4] = {front, front, -rear, -rear}, ws[4] = {half_width, -half_width,
                                                               -half_width, half_width};
    if (++self->query == 0) {  /* the counter wrapped: forget every stamp */
        memset(self->seen, 0, (size_t)self->nseg * sizeof(unsigned));
        self->query = 1;
    }
    ClearanceQuery body = {x, y, c, s, front, rear, half_width, half_diag, reach,
                           {0.0, 0.0, 0.0, 0.0}, {0.0, 0.0, 0.0, 0.0}, self->query};
    for (int k = 0; k < 4; k++) {
        body.cx[k] = x + c * us[k] - s * ws[k];
        body.cy[k] = y + s * us[k] + c * ws[k];
    }
    if (!(isfinite(x) && isfinite(y))) {
        PyErr_SetString(PyExc_ValueError, "clearance: the body's centre is not finite");
        return NULL;
    }
    /* Every segment lies inside the grid's box: a centre farther than the reach from the box
     * has none in reach. */
    const double out_x = x < self->x0 ? self->x0 - x : (x > self->x1 ? x - self->x1 : 0.0);
    const double out_y = y < self->y0 ? self->y0 - y : (y > self->y1 ? y - self->y1 : 0.0);
    if (!(hypot(out_x, out_y) < reach)) return PyFloat_FromDouble(INFINITY);
    /* The rings start at the centre's cell, or at the cell just outside the grid nearest to
     * it: `cover` below is measured from the centre itself, so it stays a true bound (below
     * zero while the centre is outside the rings, which then only stop at the whole grid). */
    double fc = floor((x - self->x0) / cs), fr = floor((y - self->y0) / cs);
    fc = fc < -1.0 ? -1.0 : (fc > (double)self->ncols ? (double)self->ncols : fc);
    fr = fr < -1.0 ? -1.0 : (fr > (double)self->nrows ? (double)self->nrows : fr);
    const Py_ssize_t c0 = (Py_ssize_t)fc, r0 = (Py_ssize_t)fr;
    double best = INFINITY;
    for (Py_ssize_t k = 0;; k++) {
        const Py_ssize_t ca = c0 - k, cb = c0 + k, ra = r0 - k, rb = r0 + k;
        const Py_ssize_t col_lo = ca > 0 ? ca : 0;
        const Py_ssize_t col_hi = cb < self->ncols ? cb : self->ncols - 1;
        const Py_ssize_t row_lo = ra > 0 ? ra : 0;
        const Py_ssize_t row_hi = rb < self->nrows ? rb : self->nrows - 1;
        for (Py_ssize_t row = row_lo; row <= row_hi; row++) {
            int touch = 0;
            if (row == ra || row == rb) {  /* the ring's top and bottom rows: every cell */
                for (Py_ssize_t col = col_lo; col <= col_hi && !touch; col++)
                    touch = clearance_cell(self, &body, row * self->ncols + col, &best);
            } else {  /* the rows between: the ring's two side cells */
                if (ca >= 0 && ca < self->ncols)
                    touch = clearance_cell(self, &body, row * self->ncols + ca, &best);
                if (!touch && cb >= 0 && cb < self->ncols && cb != ca)
                    touch = clearance_cell(self, &body, row * self->ncols + cb, &best);
            }
            if (touch) return PyFloat_FromDouble(0.0);
        }
        /* the disc around (x, y) that rings 0..k cover, and whether they cover the grid */
        const double sx0 = self->x0 + (double)ca * cs, sx1 = self->x0 + (double)(cb + 1) * cs;
        const double sy0 = self->y0 + (double)ra * cs, sy1 = self->y0 + (double)(rb + 1) * cs;
        double cover = x - sx0;
        if (sx1 - x < cover) cover = sx1 - x;
        if (y - sy0 < cover) cover = y - sy0;
        if (sy1 - y < cover) cover = sy1 - y;
        const int whole = ca <= 0 && ra <= 0 && cb >= self->ncols - 1 && rb >= self->nrows - 1;
        if (whole || cover >= reach || best < cover - half_diag - self->margin) break;
    }
    return PyFloat_FromDouble(best);
}

static PyMethodDef RayGrid_methods[] = {
    {"cast", (PyCFunction)(void (*)(void))RayGrid_cast, METH_FASTCALL,
     "cast(ox, oy, dx, dy, max_range) -> (distance mm, |cos incidence|); (inf, 0) on a miss"},
    {"sonar", (PyCFunction)(void (*)(void))RayGrid_sonar, METH_FASTCALL,
     "sonar(x, y, th, mounts, discs, max_range, min_range) -> [mm]: one ray per disc's axis"},
    {"clearance", (PyCFunction)(void (*)(void))RayGrid_clearance, METH_FASTCALL,
     "clearance(x, y, theta, front, rear, half_width, half_diag, reach) -> mm (World.box_clearance)"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject RayGridType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "p2dx_maps._raycast.RayGrid",
    .tp_basicsize = sizeof(RayGrid),
    .tp_dealloc = (destructor)RayGrid_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A segment grid's tables in C, for casting rays (see World.cast_ray).",
    .tp_methods = RayGrid_methods,
    .tp_init = (initproc)RayGrid_init,
    .tp_new = PyType_GenericNew,
};

static struct PyModuleDef raycast_module = {
    PyModuleDef_HEAD_INIT, "_raycast", "World.cast_ray's grid walk in C (same bits).", -1,
    NULL, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__raycast(void) {
    if (PyType_Ready(&RayGridType) < 0) return NULL;
    PyObject *m = PyModule_Create(&raycast_module);
    if (m == NULL) return NULL;
    Py_INCREF(&RayGridType);
    if (PyModule_AddObject(m, "RayGrid", (PyObject *)&RayGridType) < 0) {
        Py_DECREF(&RayGridType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
