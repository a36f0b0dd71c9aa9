/* The emulator's per-cycle bookkeeping in C: where a block of physics steps ends
 * (sim_device.emulator.Emulator.advance_block), which sonar discs fire at which of its steps
 * (sim_device.sonar.SonarArray's firing schedule), and the raw values of the SIP
 * (sim_device.device.ArcosDevice.sip).
 *
 * Each is the twin of Python code that stays the reference: the clocks are accumulated by the
 * same additions, the firing times and raw values computed by the same float operations in the
 * same order (build with -ffp-contract=off), rounded as Python's round() rounds (half to even,
 * rint in the default rounding mode), so a block ends at the same step, fires the same discs
 * and sends the same SIP with either. Times are simulated seconds, lengths mm.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>

/* The schedule's tolerance, sonar._TIME_EPS: a step that lands on a firing time fires nothing. */
static const double TIME_EPS = 1e-9;

/* event_steps(t, session_t, dt, max_steps, next_sip, horizon, quiet_from, watchdog_s)
 * -> (steps, t, session_t): the clocks advanced step by step (t += dt, session_t += dt) up to
 * max_steps, stopping after the first step at which a SIP falls due (t + 1e-9 >= next_sip),
 * the session clock reaches horizon, or the silence since quiet_from exceeds watchdog_s. */
static PyObject *event_steps(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 8) {
        PyErr_Format(PyExc_TypeError, "event_steps takes 8 arguments, got %zd", nargs);
        return NULL;
    }
    double v[8];
    for (int i = 0; i < 8; i++) {
        if (i == 3) continue;
        v[i] = PyFloat_AsDouble(args[i]);
        if (v[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    const Py_ssize_t max_steps = PyLong_AsSsize_t(args[3]);
    if (max_steps == -1 && PyErr_Occurred()) return NULL;
    double t = v[0], st = v[1];
    const double dt = v[2], next_sip = v[4], horizon = v[5], quiet_from = v[6], watchdog = v[7];
    Py_ssize_t n = 0;
    while (n < max_steps) {
        t += dt;
        st += dt;
        n++;
        if (t + 1e-9 >= next_sip || st >= horizon || t - quiet_from > watchdog) break;
    }
    return Py_BuildValue("(ndd)", n, t, st);
}

typedef struct {
    double time;
    long array;
    long disc;
} Firing;

/* Python's order of (time, array, disc) tuples. */
static int firing_before(const Firing *a, const Firing *b) {
    if (a->time != b->time) return a->time < b->time;
    if (a->array != b->array) return a->array < b->array;
    return a->disc < b->disc;
}

/* One array's schedule, read from and written back to SonarArray's lists. */
typedef struct {
    double base;
    long long k;
    long pos;
    Py_ssize_t n_seq;
    long *seq;
} ArrayState;

static int read_long(PyObject *list, Py_ssize_t i, long long *out) {
    *out = PyLong_AsLongLong(PyList_GET_ITEM(list, i));
    return *out == -1 && PyErr_Occurred() ? -1 : 0;
}

/* firings(t, dt, steps, bases, ks, positions, sequences, period, enabled, quiet_until)
 * -> (firings, quiet_until). The schedule of SonarArray._due at each step's time (t += dt,
 * ``steps`` times) that is not before the quiet time: ``firings`` lists (step index, time,
 * [disc, ...]) for the steps at which discs fire, in firing order. ``ks`` and ``positions``
 * (lists of ints, one per array) are updated in place, as the Python schedule updates them;
 * ``sequences`` is the firing order per array (lists of 0-based discs). */
static PyObject *firings(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 10) {
        PyErr_Format(PyExc_TypeError, "firings takes 10 arguments, got %zd", nargs);
        return NULL;
    }
    double t = PyFloat_AsDouble(args[0]);
    const double dt = PyFloat_AsDouble(args[1]);
    const Py_ssize_t steps = PyLong_AsSsize_t(args[2]);
    PyObject *bases = args[3], *ks = args[4], *positions = args[5], *sequences = args[6];
    const double period = PyFloat_AsDouble(args[7]);
    const int on = PyObject_IsTrue(args[8]);
    double quiet = PyFloat_AsDouble(args[9]);
    if (PyErr_Occurred()) return NULL;
    if (!PyList_Check(bases) || !PyList_Check(ks) || !PyList_Check(positions)
        || !PyList_Check(sequences)) {
        PyErr_SetString(PyExc_TypeError, "bases, ks, positions and sequences must be lists");
        return NULL;
    }
    const Py_ssize_t n_arrays = PyList_GET_SIZE(bases);
    if (PyList_GET_SIZE(ks) != n_arrays || PyList_GET_SIZE(positions) != n_arrays
        || PyList_GET_SIZE(sequences) < n_arrays) {
        PyErr_SetString(PyExc_ValueError, "one k, position and sequence per array");
        return NULL;
    }
    PyObject *result = NULL, *out = NULL;
    ArrayState *arrays = PyMem_Calloc((size_t)(n_arrays > 0 ? n_arrays : 1), sizeof(ArrayState));
    Firing *fired = NULL;
    if (arrays == NULL) return PyErr_NoMemory();
    Py_ssize_t most = 0;  /* one step fires at most every array's whole sequence */
    for (Py_ssize_t a = 0; a < n_arrays; a++) {
        ArrayState *s = &arrays[a];
        long long pos;
        s->base = PyFloat_AsDouble(PyList_GET_ITEM(bases, a));
        if ((s->base == -1.0 && PyErr_Occurred()) || read_long(ks, a, &s->k) < 0
            || read_long(positions, a, &pos) < 0)
            goto done;
        s->pos = (long)pos;
        PyObject *seq = PyList_GET_ITEM(sequences, a);
        if (!PyList_Check(seq)) {
            PyErr_SetString(PyExc_TypeError, "each sequence must be a list");
            goto done;
        }
        s->n_seq = PyList_GET_SIZE(seq);
        s->seq = PyMem_Calloc((size_t)(s->n_seq > 0 ? s->n_seq : 1), sizeof(long));
        if (s->seq == NULL) {
            PyErr_NoMemory();
            goto done;
        }
        for (Py_ssize_t i = 0; i < s->n_seq; i++) {
            long long d;
            if (read_long(seq, i, &d) < 0) goto done;
            s->seq[i] = (long)d;
        }
        most += s->n_seq;
    }
    fired = PyMem_Calloc((size_t)(most > 0 ? most : 1), sizeof(Firing));
    out = PyList_New(0);
    if (fired == NULL || out == NULL) {
        if (fired == NULL) PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t step = 0; step < steps; step++) {
        t += dt;
        if (t < quiet) continue;
        Py_ssize_t count = 0;
        double bound = INFINITY;
        for (Py_ssize_t a = 0; a < n_arrays; a++) {
            ArrayState *s = &arrays[a];
            const long long due = (long long)ceil((t - s->base) / period - TIME_EPS);
            if (due > s->k) {
                const long long n_new = due - s->k;
                if (on && s->n_seq > 0) {
                    const long long skip = n_new - s->n_seq > 0 ? n_new - s->n_seq : 0;
                    for (long long k = s->k + skip; k < due; k++) {
                        Firing f = {s->base + (double)k * period, (long)a,
                                    s->seq[(s->pos + (k - s->k)) % s->n_seq]};
                        Py_ssize_t at = count++;  /* insertion sort into firing order */
                        while (at > 0 && firing_before(&f, &fired[at - 1])) {
                            fired[at] = fired[at - 1];
                            at--;
                        }
                        fired[at] = f;
                    }
                    s->pos = (long)((s->pos + n_new) % s->n_seq);
                }
                s->k = due;
            }
            const double nxt = s->base + ((double)s->k + 0.1 * TIME_EPS) * period;
            if (nxt < bound) bound = nxt;
        }
        quiet = bound;
        if (count == 0) continue;
        PyObject *discs = PyList_New(count);
        if (discs == NULL) goto done;
        for (Py_ssize_t i = 0; i < count; i++) {
            PyObject *d = PyLong_FromLong(fired[i].disc);
            if (d == NULL) {
                Py_DECREF(discs);
                goto done;
            }
            PyList_SET_ITEM(discs, i, d);
        }
        PyObject *entry = Py_BuildValue("(ndN)", step, t, discs);
        if (entry == NULL || PyList_Append(out, entry) < 0) {
            Py_XDECREF(entry);
            goto done;
        }
        Py_DECREF(entry);
    }
    for (Py_ssize_t a = 0; a < n_arrays; a++) {
        PyObject *k = PyLong_FromLongLong(arrays[a].k);
        PyObject *pos = PyLong_FromLong(arrays[a].pos);
        if (k == NULL || pos == NULL) {
            Py_XDECREF(k);
            Py_XDECREF(pos);
            goto done;
        }
        PyList_SetItem(ks, a, k);  /* steals the references */
        PyList_SetItem(positions, a, pos);
    }
    result = Py_BuildValue("(Od)", out, quiet);
done:
    Py_XDECREF(out);
    for (Py_ssize_t a = 0; a < n_arrays; a++) PyMem_Free(arrays[a].seq);
    PyMem_Free(arrays);
    PyMem_Free(fired);
    return result;
}


/* Python's int(round(v)) for a float, when it fits comfortably in a long long; 0 when v is
 * not finite or too large, so that the caller leaves the case to Python. */
static int round_half_even(double v, long long *out) {
    if (!(fabs(v) < 9.0e18)) return 0;
    *out = (long long)rint(v);
    return 1;
}

static long long clamp16(long long v) { return v < -32768 ? -32768 : (v > 32767 ? 32767 : v); }

/* sip_values(x, y, th, left, right, t_s, dist_conv, vel_conv, diff_conv, range_conv, max_raw,
 *            readings, last_ranges)
 * -> (moving, xpos, ypos, thpos, lvel, rvel, rotvel, uc_time_ms, sonar) | None:
 * the raw SIP values of ArcosDevice.sip from the odometry pose (mm, mm, rad), the wheel speeds
 * (mm/s) and the controller's clock (s); ``readings`` are (disc, range mm) pairs, written into
 * ``last_ranges`` (a list indexed by disc) and returned as (disc, raw range) pairs. None when a
 * value is not finite or out of all proportion (ArcosDevice._sip_values_python decides then). */
static PyObject *sip_values(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 13) {
        PyErr_Format(PyExc_TypeError, "sip_values takes 13 arguments, got %zd", nargs);
        return NULL;
    }
    double v[10];
    for (int i = 0; i < 10; i++) {
        v[i] = PyFloat_AsDouble(args[i]);
        if (v[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    const double x = v[0], y = v[1], th = v[2], left = v[3], right = v[4], t_s = v[5];
    const double dist_conv = v[6], vel_conv = v[7], diff_conv = v[8], range_conv = v[9];
    const long long max_raw = PyLong_AsLongLong(args[10]);
    if (max_raw == -1 && PyErr_Occurred()) return NULL;
    PyObject *readings = args[11], *last = args[12];
    if (!PyList_Check(readings) || !PyList_Check(last)) {
        PyErr_SetString(PyExc_TypeError, "readings and last_ranges must be lists");
        return NULL;
    }
    long long xpos, ypos, thpos, lvel, rvel, rotvel, uc;
    const double w_deg = (right - left) / 2 * diff_conv * (180.0 / M_PI);  /* math.degrees */
    if (!round_half_even(x / dist_conv, &xpos) || !round_half_even(y / dist_conv, &ypos)
        || !round_half_even(th / (2 * M_PI / 4096), &thpos)
        || !round_half_even(left / vel_conv, &lvel) || !round_half_even(right / vel_conv, &rvel)
        || !round_half_even(w_deg * 10, &rotvel) || !round_half_even(t_s * 1000.0, &uc))
        Py_RETURN_NONE;
    const Py_ssize_t n = PyList_GET_SIZE(readings), n_last = PyList_GET_SIZE(last);
    for (Py_ssize_t i = 0; i < n; i++) {  /* every range converts, or Python decides */
        PyObject *pair = PyList_GET_ITEM(readings, i);
        if (!PyTuple_Check(pair) || PyTuple_GET_SIZE(pair) != 2) {
            PyErr_SetString(PyExc_TypeError, "each reading must be a (disc, range) tuple");
            return NULL;
        }
        const double rng = PyFloat_AsDouble(PyTuple_GET_ITEM(pair, 1));
        long long raw;
        if (rng == -1.0 && PyErr_Occurred()) return NULL;
        if (!round_half_even(rng / range_conv, &raw)) Py_RETURN_NONE;
    }
    PyObject *sonar = PyList_New(n);
    if (sonar == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *pair = PyList_GET_ITEM(readings, i);
        PyObject *disc = PyTuple_GET_ITEM(pair, 0), *rng = PyTuple_GET_ITEM(pair, 1);
        const Py_ssize_t d = PyLong_AsSsize_t(disc);
        if (d == -1 && PyErr_Occurred()) goto fail;
        if (d < -n_last || d >= n_last) {
            PyErr_SetString(PyExc_IndexError, "list assignment index out of range");
            goto fail;
        }
        Py_INCREF(rng);
        PyList_SetItem(last, d < 0 ? d + n_last : d, rng);  /* steals rng */
        long long raw = 0;
        round_half_even(PyFloat_AsDouble(rng) / range_conv, &raw);
        PyObject *out = Py_BuildValue("(OL)", disc, raw < max_raw ? raw : max_raw);
        if (out == NULL) goto fail;
        PyList_SET_ITEM(sonar, i, out);
    }
    long long th_mod = thpos % 4096;  /* Python's % on ints: never negative here */
    if (th_mod < 0) th_mod += 4096;
    return Py_BuildValue("(OLLLLLLLN)", (fabs(left) > 0.5 || fabs(right) > 0.5) ? Py_True : Py_False,
                         xpos & 0xFFFF, ypos & 0xFFFF, th_mod < 2048 ? th_mod : th_mod - 4096,
                         clamp16(lvel), clamp16(rvel), clamp16(rotvel), uc & 0xFFFFFFFFLL,
                         sonar);
fail:
    Py_DECREF(sonar);
    return NULL;
}

static PyMethodDef block_methods[] = {
    {"event_steps", (PyCFunction)(void (*)(void))event_steps, METH_FASTCALL,
     "Where a block of physics steps ends; see sim_device/_emulator.c."},
    {"firings", (PyCFunction)(void (*)(void))firings, METH_FASTCALL,
     "The sonar discs that fire within a block of steps; see sim_device/_emulator.c."},
    {"sip_values", (PyCFunction)(void (*)(void))sip_values, METH_FASTCALL,
     "The raw values of the emulator's SIP; see sim_device/_emulator.c."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef block_module = {
    PyModuleDef_HEAD_INIT, "_emulator",
    "The emulator's block end, sonar firings and SIP values in C (the same as the Python).",
    -1, block_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__emulator(void) { return PyModule_Create(&block_module); }
