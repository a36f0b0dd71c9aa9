/* The byte-level core of p2dx_bridge.framing in C: the ARCOS checksum, the wire frame of a
 * validated packet, and the header scan of the stream decoder.
 *
 * Each function is the twin of a Python one in framing.py (_checksum_python, _frame_python,
 * _scan_python), which stays the reference: the tests compare the two on random packets and
 * on random damaged streams. Validation (id range, count limit) and the decoder's counters
 * stay in Python; these only move bytes. ARCOS.md 1.1-1.2 for the layout.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#define HEADER0 0xFA
#define HEADER1 0xFB
#define MIN_COUNT 3

/* scan codes, as framing.py names them */
enum { SCAN_NONE = 0, SCAN_PARTIAL = 1, SCAN_BAD_COUNT = 2, SCAN_FRAME = 3, SCAN_BAD_CHECKSUM = 4 };

/* Sum of the big-endian 16-bit words mod 65536; an odd last byte XORed into the low byte. */
static unsigned sum_words(const unsigned char *p, Py_ssize_t n) {
    unsigned long long total = 0;
    Py_ssize_t i = 0;
    for (; i + 1 < n; i += 2) total += (unsigned)(p[i] << 8 | p[i + 1]);
    unsigned chk = (unsigned)(total & 0xFFFFu);
    if (n & 1) chk ^= p[n - 1];
    return chk;
}

/* checksum(body) -> int: the checksum of ``body`` (id byte through last payload byte). */
static PyObject *checksum(PyObject *module, PyObject *arg) {
    (void)module;
    Py_buffer view;
    if (PyObject_GetBuffer(arg, &view, PyBUF_SIMPLE) < 0) return NULL;
    const unsigned chk = sum_words((const unsigned char *)view.buf, view.len);
    PyBuffer_Release(&view);
    return PyLong_FromUnsignedLong(chk);
}

/* frame(packet_id, payload) -> bytes: FA FB count id payload chk_hi chk_lo, with
 * count = len(payload) + 3. The caller has checked the id (0..255) and the count limit. */
static PyObject *frame(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "frame takes 2 arguments, got %zd", nargs);
        return NULL;
    }
    const long packet_id = PyLong_AsLong(args[0]);
    if (packet_id == -1 && PyErr_Occurred()) return NULL;
    if (packet_id < 0 || packet_id > 0xFF) {
        PyErr_Format(PyExc_ValueError, "packet id %ld is not a byte", packet_id);
        return NULL;
    }
    Py_buffer view;
    if (PyObject_GetBuffer(args[1], &view, PyBUF_SIMPLE) < 0) return NULL;
    const Py_ssize_t n = view.len;
    if (n + 3 > 0xFF) {
        PyBuffer_Release(&view);
        PyErr_Format(PyExc_ValueError, "a payload of %zd bytes does not fit a count byte", n);
        return NULL;
    }
    PyObject *out = PyBytes_FromStringAndSize(NULL, n + 6);
    if (out == NULL) {
        PyBuffer_Release(&view);
        return NULL;
    }
    unsigned char *w = (unsigned char *)PyBytes_AS_STRING(out);
    w[0] = HEADER0;
    w[1] = HEADER1;
    w[2] = (unsigned char)(n + 3);
    w[3] = (unsigned char)packet_id;
    if (n > 0) memcpy(w + 4, view.buf, (size_t)n);
    PyBuffer_Release(&view);
    const unsigned chk = sum_words(w + 3, n + 1);
    w[n + 4] = (unsigned char)(chk >> 8);
    w[n + 5] = (unsigned char)(chk & 0xFF);
    return out;
}

/* scan(buf, pos, max_count) -> (code, idx, end): the next event in ``buf`` from ``pos`` on.
 *   NONE: no header from pos on; idx = end = where the unscanned tail starts (the last byte
 *         when it is a lone FA, which may be half a header; else len(buf)).
 *   PARTIAL: a header at idx whose packet is not all here yet (end = where it would end,
 *         or idx when even the count byte is missing).
 *   BAD_COUNT: a header at idx with a count below 3 or above max_count; end = idx + 3.
 *   FRAME / BAD_CHECKSUM: a whole packet at idx..end whose checksum matches / does not. */
static PyObject *scan(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 3) {
        PyErr_Format(PyExc_TypeError, "scan takes 3 arguments, got %zd", nargs);
        return NULL;
    }
    const Py_ssize_t pos = PyLong_AsSsize_t(args[1]);
    if (pos == -1 && PyErr_Occurred()) return NULL;
    const long max_count = PyLong_AsLong(args[2]);
    if (max_count == -1 && PyErr_Occurred()) return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(args[0], &view, PyBUF_SIMPLE) < 0) return NULL;
    const unsigned char *p = (const unsigned char *)view.buf;
    const Py_ssize_t n = view.len;
    int code = SCAN_NONE;
    Py_ssize_t idx = -1, end = 0;
    for (Py_ssize_t i = pos < 0 ? 0 : pos; i + 1 < n; i++) {
        if (p[i] == HEADER0 && p[i + 1] == HEADER1) {
            idx = i;
            break;
        }
    }
    if (idx < 0) {
        end = (n > pos && n > 0 && p[n - 1] == HEADER0) ? n - 1 : n;
        idx = end;
    } else if (n < idx + 3) {
        code = SCAN_PARTIAL;
        end = idx;
    } else {
        const long count = p[idx + 2];
        if (count < MIN_COUNT || count > max_count) {
            code = SCAN_BAD_COUNT;
            end = idx + 3;
        } else {
            end = idx + 3 + count;
            if (n < end) {
                code = SCAN_PARTIAL;
            } else {
                const unsigned sent = (unsigned)(p[end - 2] << 8 | p[end - 1]);
                code = sum_words(p + idx + 3, count - 2) == sent ? SCAN_FRAME : SCAN_BAD_CHECKSUM;
            }
        }
    }
    PyBuffer_Release(&view);
    return Py_BuildValue("(inn)", code, idx, end);
}

static PyMethodDef methods[] = {
    {"checksum", (PyCFunction)checksum, METH_O, "The ARCOS checksum of a packet body."},
    {"frame", (PyCFunction)(void (*)(void))frame, METH_FASTCALL,
     "The wire bytes of a validated packet: frame(packet_id, payload)."},
    {"scan", (PyCFunction)(void (*)(void))scan, METH_FASTCALL,
     "The next decoder event in a buffer: scan(buf, pos, max_count) -> (code, idx, end)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT, "_framing", "ARCOS framing's byte work in C.", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__framing(void) { return PyModule_Create(&module_def); }
