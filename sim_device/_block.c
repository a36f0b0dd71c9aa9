/* The bookkeeping of one block of the emulator's physics steps in C: where the block ends
 * (sim_device.emulator.Emulator.advance_block) and which sonar discs fire at which of its
 * steps (sim_device.sonar.SonarArray's firing schedule).
 *
 * Both are twins of Python loops that stay the reference: the clocks are accumulated by the
 * same additions, the firing times computed by the same float operations in the same order
 * (build with -ffp-contract=off), so a block ends at the same step and fires the same discs
 * with either. Times are simulated seconds.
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

static PyMethodDef block_methods[] = {
    {"event_steps", (PyCFunction)(void (*)(void))event_steps, METH_FASTCALL,
     "Where a block of physics steps ends; see sim_device/_block.c."},
    {"firings", (PyCFunction)(void (*)(void))firings, METH_FASTCALL,
     "The sonar discs that fire within a block of steps; see sim_device/_block.c."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef block_module = {
    PyModuleDef_HEAD_INIT, "_block",
    "The emulator block's end and sonar firings in C (the same steps and discs as the Python).",
    -1, block_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__block(void) { return PyModule_Create(&block_module); }
