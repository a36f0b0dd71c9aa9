/* The byte-level core of p2dx_bridge.framing in C: the ARCOS checksum, the wire frame of a
 * validated packet, and the header scan of the stream decoder.
 *
 * Each function is the twin of a Python one in framing.py (_checksum_python, _frame_python,
 * _scan_python) or sip.py (the SIP layout, _sip_frame_python), which stays the reference: the
 * tests compare the two on random packets and on random damaged streams. Validation (id range, count limit) and the decoder's counters
 * stay in Python; these only move bytes. ARCOS.md 1.1-1.2 for the layout.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "records.h"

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

/* The argument count and the leading int argument (a packet id or type) of a call
 * name(id, ...) that takes ``want`` arguments; -1 with TypeError or the int's error set. */
static int id_and_count(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want,
                        const char *name, long *id) {
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s takes %zd arguments, got %zd", name, want, nargs);
        return -1;
    }
    *id = PyLong_AsLong(args[0]);
    return *id == -1 && PyErr_Occurred() ? -1 : 0;
}

/* frame(packet_id, payload) -> bytes: FA FB count id payload chk_hi chk_lo, with
 * count = len(payload) + 3. The caller has checked the id (0..255) and the count limit. */
static PyObject *frame(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    long packet_id;
    if (id_and_count(args, nargs, 2, "frame", &packet_id) < 0) return NULL;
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


/* One SIP field's width and signedness, as the struct layout of sip.py gives them. */
typedef struct {
    const char *name;
    int bytes;
    int is_signed;
} Field;

static const Field FIXED[] = {
    {"XPOS", 2, 0}, {"YPOS", 2, 0}, {"THPOS", 2, 1}, {"L VEL", 2, 1}, {"R VEL", 2, 1},
    {"BATTERY", 1, 0}, {"STALL AND BUMPERS", 2, 0}, {"CONTROL", 2, 1}, {"FLAGS", 2, 0},
    {"COMPASS", 1, 0},
};
static const Field TAIL[] = {
    {"GRIP", 1, 0}, {"ANPORT", 1, 0}, {"ANALOG", 1, 0}, {"DIGIN", 1, 0}, {"DIGOUT", 1, 0},
    {"BATTERYX10", 2, 0}, {"CHARGESTATE", 1, 0}, {"ROTVEL", 2, 1}, {"FAULTFLAGS", 2, 0},
    {"LATVEL", 2, 1}, {"TEMPERATURE", 1, 1}, {"SOC", 1, 1},
};
#define N_FIXED 10
#define P2OS_TAIL 5
#define ARCOS_TAIL 12
#define MAX_SIP_READINGS 127
#define MAX_FRAME_COUNT 200

/* Write ``value`` (a Python int) little-endian in ``f``'s width at w; -1 with OverflowError
 * naming the field when it does not fit (struct.error's case in the Python layout). */
static int put_field(unsigned char **w, PyObject *value, const Field *f) {
    const long long v = PyLong_AsLongLong(value);
    if (v == -1 && PyErr_Occurred()) return -1;
    const long long lo = f->is_signed ? -(1LL << (8 * f->bytes - 1)) : 0;
    const long long hi = f->is_signed ? (1LL << (8 * f->bytes - 1)) - 1 : (1LL << (8 * f->bytes)) - 1;
    if (v < lo || v > hi) {
        PyErr_Format(PyExc_OverflowError, "%s = %lld outside %lld..%lld", f->name, v, lo, hi);
        return -1;
    }
    const unsigned long long u = (unsigned long long)v;
    for (int i = 0; i < f->bytes; i++) *(*w)++ = (unsigned char)(u >> (8 * i));
    return 0;
}

/* sip_frame(packet_type, fixed, sonar, tail, uc_time_ms) -> bytes: the whole SIP frame,
 * the layout of sip.sip_payload inside the frame of frame(). ``fixed``: the 10 values XPOS ..
 * COMPASS; ``sonar``: (disc, raw range) pairs; ``tail``: 5 (P2OS) or 12 (ARCOS) values;
 * ``uc_time_ms``: None or a u32 after an ARCOS tail. A packet type that is not a byte, more
 * than 127 readings, a tail of another length, uC TIME without the ARCOS tail or a byte count
 * over the limit raise ValueError (sip.py then names which); a value outside its field raises
 * OverflowError. */
static PyObject *sip_frame(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    long packet_type;
    if (id_and_count(args, nargs, 5, "sip_frame", &packet_type) < 0) return NULL;
    PyObject *fixed = PySequence_Fast(args[1], "fixed must be a sequence");
    if (fixed == NULL) return NULL;
    PyObject *sonar = PySequence_Fast(args[2], "sonar must be a sequence");
    PyObject *tail = sonar == NULL ? NULL : PySequence_Fast(args[3], "tail must be a sequence");
    PyObject *out = NULL;
    if (tail == NULL) goto done;
    const Py_ssize_t n_sonar = PySequence_Fast_GET_SIZE(sonar);
    const Py_ssize_t n_tail = PySequence_Fast_GET_SIZE(tail);
    const int has_uc = args[4] != Py_None;
    if (packet_type < 0 || packet_type > 0xFF || PySequence_Fast_GET_SIZE(fixed) != N_FIXED
        || n_sonar > MAX_SIP_READINGS || (n_tail != P2OS_TAIL && n_tail != ARCOS_TAIL)
        || (has_uc && n_tail != ARCOS_TAIL)) {
        PyErr_SetString(PyExc_ValueError, "not a SIP layout: id, 10 fixed values, at most 127 "
                                          "readings, 5 or 12 tail values, uC TIME after 12");
        goto done;
    }
    const Py_ssize_t tail_bytes = n_tail == ARCOS_TAIL ? 16 : 5;
    const Py_ssize_t n = 18 + 1 + 3 * n_sonar + tail_bytes + (has_uc ? 4 : 0);
    if (n + 3 > MAX_FRAME_COUNT) {
        PyErr_Format(PyExc_ValueError, "a SIP of %zd bytes exceeds the count limit", n + 3);
        goto done;
    }
    out = PyBytes_FromStringAndSize(NULL, n + 6);
    if (out == NULL) goto done;
    unsigned char *start = (unsigned char *)PyBytes_AS_STRING(out);
    unsigned char *w = start;
    *w++ = HEADER0;
    *w++ = HEADER1;
    *w++ = (unsigned char)(n + 3);
    *w++ = (unsigned char)packet_type;
    PyObject **items = PySequence_Fast_ITEMS(fixed);
    for (int i = 0; i < N_FIXED; i++)
        if (put_field(&w, items[i], &FIXED[i]) < 0) goto fail;
    *w++ = (unsigned char)n_sonar;
    static const Field DISC = {"sonar number", 1, 0}, RANGE = {"sonar range", 2, 0};
    items = PySequence_Fast_ITEMS(sonar);
    for (Py_ssize_t i = 0; i < n_sonar; i++) {
        PyObject *pair = items[i];
        if (!PyTuple_Check(pair) || PyTuple_GET_SIZE(pair) != 2) {
            PyErr_SetString(PyExc_TypeError, "each sonar reading must be a (disc, range) tuple");
            goto fail;
        }
        if (put_field(&w, PyTuple_GET_ITEM(pair, 0), &DISC) < 0
            || put_field(&w, PyTuple_GET_ITEM(pair, 1), &RANGE) < 0)
            goto fail;
    }
    items = PySequence_Fast_ITEMS(tail);
    for (Py_ssize_t i = 0; i < n_tail; i++)
        if (put_field(&w, items[i], &TAIL[i]) < 0) goto fail;
    if (has_uc) {
        static const Field UC = {"uC TIME", 4, 0};
        if (put_field(&w, args[4], &UC) < 0) goto fail;
    }
    const unsigned chk = sum_words(start + 3, n + 1);
    *w++ = (unsigned char)(chk >> 8);
    *w++ = (unsigned char)(chk & 0xFF);
    goto done;
fail:
    Py_CLEAR(out);
done:
    Py_XDECREF(fixed);
    Py_XDECREF(sonar);
    Py_XDECREF(tail);
    return out;
}

/* The records sip_decode builds (bind_sip): Sip, SonarReading, and the two SipTail members. */
static RecordLayout sip_layout, reading_layout;
static PyObject *tail_arcos, *tail_p2os;

#define SIP_FIELDS 26
#define FIXED_BYTES 19 /* XPOS .. COMPASS and the reading count */

/* bind_sip(Sip, SonarReading, SipTail.ARCOS, SipTail.P2OS): the types sip_decode builds. */
static PyObject *bind_sip(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 4) {
        PyErr_Format(PyExc_TypeError, "bind_sip takes 4 arguments, got %zd", nargs);
        return NULL;
    }
    RecordLayout sip, reading;
    if (record_layout(&sip, args[0]) < 0) return NULL;
    if (record_layout(&reading, args[1]) < 0) {
        record_layout_clear(&sip);
        return NULL;
    }
    if (sip.n_fields != SIP_FIELDS || reading.n_fields != 2) {
        record_layout_clear(&sip);
        record_layout_clear(&reading);
        PyErr_SetString(PyExc_TypeError, "bind_sip needs the 26-field Sip and 2-field reading");
        return NULL;
    }
    record_layout_clear(&sip_layout);
    record_layout_clear(&reading_layout);
    sip_layout = sip;
    reading_layout = reading;
    Py_INCREF(args[2]);
    Py_INCREF(args[3]);
    Py_XSETREF(tail_arcos, args[2]);
    Py_XSETREF(tail_p2os, args[3]);
    Py_RETURN_NONE;
}

/* The arguments of a decoder called as name(packet_id, payload): the id, and the payload's
 * buffer (to release); -1 with an error set when they are not that or ``lay`` is not bound. */
static int packet_args(PyObject *const *args, Py_ssize_t nargs, const char *name,
                       const RecordLayout *lay, long *id, Py_buffer *view) {
    if (lay->type == NULL) {
        PyErr_Format(PyExc_RuntimeError, "%s before its record type was bound", name);
        return -1;
    }
    if (id_and_count(args, nargs, 2, name, id) < 0) return -1;
    return PyObject_GetBuffer(args[1], view, PyBUF_SIMPLE);
}

static unsigned u16_at(const unsigned char *p) { return (unsigned)(p[0] | p[1] << 8); }
static int s16_at(const unsigned char *p) { return (int)(short)(unsigned short)u16_at(p); }

/* sip_decode(packet_type, payload) -> Sip | None: the SIP of sip.decode_sip_payload's rules
 * (the same record), or None for anything that rule refuses, so that the Python decoder names
 * the reason. Every value comes from a field of its width, so the record is valid as built. */
static PyObject *sip_decode(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    long packet_type;
    Py_buffer view;
    if (packet_args(args, nargs, "sip_decode", &sip_layout, &packet_type, &view) < 0)
        return NULL;
    const unsigned char *p = (const unsigned char *)view.buf;
    const Py_ssize_t size = view.len;
    PyObject *result = NULL;
    if (packet_type < 0x30 || packet_type > 0x3F || size < FIXED_BYTES) goto refuse;
    const Py_ssize_t count = p[18];
    const Py_ssize_t at = FIXED_BYTES + 3 * count;
    if (count > MAX_SIP_READINGS || size < at) goto refuse;
    const Py_ssize_t rest = size - at;
    const int arcos = rest >= 16;
    if (!arcos && rest < 5) goto refuse;
    PyObject *sonar = PyTuple_New(count);
    if (sonar == NULL) goto done;
    for (Py_ssize_t i = 0; i < count; i++) {
        const unsigned char *r = p + FIXED_BYTES + 3 * i;
        PyObject *v[2] = {PyLong_FromLong(r[0]), PyLong_FromLong((long)u16_at(r + 1))};
        PyObject *reading = record_new(&reading_layout, v);
        if (reading == NULL) {
            Py_DECREF(sonar);
            goto done;
        }
        PyTuple_SET_ITEM(sonar, i, reading);
    }
    const unsigned char *t = p + at;
    PyObject *v[SIP_FIELDS] = {
        PyLong_FromLong(packet_type), PyLong_FromLong((long)u16_at(p)),
        PyLong_FromLong((long)u16_at(p + 2)), PyLong_FromLong(s16_at(p + 4)),
        PyLong_FromLong(s16_at(p + 6)), PyLong_FromLong(s16_at(p + 8)), PyLong_FromLong(p[10]),
        PyLong_FromLong((long)u16_at(p + 11)), PyLong_FromLong(s16_at(p + 13)),
        PyLong_FromLong((long)u16_at(p + 15)), PyLong_FromLong(p[17]), sonar,
        PyLong_FromLong(t[0]), PyLong_FromLong(t[1]), PyLong_FromLong(t[2]),
        PyLong_FromLong(t[3]), PyLong_FromLong(t[4]), NULL,
    };
    if (arcos) {
        Py_INCREF(tail_arcos);
        v[17] = tail_arcos;
        v[18] = PyLong_FromLong((long)u16_at(t + 5));
        v[19] = PyLong_FromLong(t[7]);
        v[20] = PyLong_FromLong(s16_at(t + 8));
        v[21] = PyLong_FromLong((long)u16_at(t + 10));
        v[22] = PyLong_FromLong(s16_at(t + 12));
        v[23] = PyLong_FromLong((signed char)t[14]);
        v[24] = PyLong_FromLong((signed char)t[15]);
        if (rest - 16 >= 4) {
            const unsigned long uc = (unsigned long)t[16] | (unsigned long)t[17] << 8
                                     | (unsigned long)t[18] << 16 | (unsigned long)t[19] << 24;
            v[25] = PyLong_FromUnsignedLong(uc);
        } else {
            Py_INCREF(Py_None);
            v[25] = Py_None;
        }
    } else {
        Py_INCREF(tail_p2os);
        v[17] = tail_p2os;
        static const long defaults[7] = {0, 0, 0, 0, 0, -127, 0};
        for (int i = 0; i < 7; i++) v[18 + i] = PyLong_FromLong(defaults[i]);
        Py_INCREF(Py_None);
        v[25] = Py_None;
    }
    result = record_new(&sip_layout, v);
    goto done;
refuse:
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&view);
    return result;
}

/* The records frames() and command_decode() build (bind_frame, bind_command). */
static RecordLayout frame_layout, command_layout;

static PyObject *bind_layout(RecordLayout *lay, PyObject *type, Py_ssize_t n_fields) {
    RecordLayout fresh;
    if (record_layout(&fresh, type) < 0) return NULL;
    if (fresh.n_fields != n_fields) {
        record_layout_clear(&fresh);
        PyErr_Format(PyExc_TypeError, "%R: a record of %zd fields is needed", type, n_fields);
        return NULL;
    }
    record_layout_clear(lay);
    *lay = fresh;
    Py_RETURN_NONE;
}

/* bind_frame(Frame): the record frames() builds (packet_id, payload). */
static PyObject *bind_frame(PyObject *module, PyObject *type) {
    (void)module;
    return bind_layout(&frame_layout, type, 2);
}

/* bind_command(ClientCommand): the record command_decode() builds (command, value, text). */
static PyObject *bind_command(PyObject *module, PyObject *type) {
    (void)module;
    return bind_layout(&command_layout, type, 3);
}

/* frames(buf, pos, max_count) -> (frames, pos): the whole, valid packets that follow one
 * another from ``pos`` on, as Frame records, and where the first byte that is not one of
 * them starts (a partial or damaged packet, garbage, the end). The decoder's loop takes what
 * follows with scan(), as it takes everything without this. */
static PyObject *frames(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 3) {
        PyErr_Format(PyExc_TypeError, "frames takes 3 arguments, got %zd", nargs);
        return NULL;
    }
    if (frame_layout.type == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "frames before bind_frame");
        return NULL;
    }
    Py_ssize_t pos = PyLong_AsSsize_t(args[1]);
    if (pos == -1 && PyErr_Occurred()) return NULL;
    const long max_count = PyLong_AsLong(args[2]);
    if (max_count == -1 && PyErr_Occurred()) return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(args[0], &view, PyBUF_SIMPLE) < 0) return NULL;
    const unsigned char *p = (const unsigned char *)view.buf;
    const Py_ssize_t n = view.len;
    PyObject *out = PyList_New(0), *result = NULL;
    if (out == NULL) goto done;
    if (pos < 0) pos = 0;
    while (pos + 3 <= n && p[pos] == HEADER0 && p[pos + 1] == HEADER1) {
        const long count = p[pos + 2];
        const Py_ssize_t end = pos + 3 + count;
        if (count < MIN_COUNT || count > max_count || end > n) break;
        const unsigned sent = (unsigned)(p[end - 2] << 8 | p[end - 1]);
        if (sum_words(p + pos + 3, count - 2) != sent) break;
        PyObject *v[2] = {PyLong_FromLong(p[pos + 3]),
                          PyBytes_FromStringAndSize((const char *)p + pos + 4, count - 3)};
        PyObject *frame = record_new(&frame_layout, v);
        if (frame == NULL || PyList_Append(out, frame) < 0) {
            Py_XDECREF(frame);
            goto done;
        }
        Py_DECREF(frame);
        pos = end;
    }
    result = Py_BuildValue("(On)", out, pos);
done:
    Py_XDECREF(out);
    PyBuffer_Release(&view);
    return result;
}

#define ARG_INT 0x3B
#define ARG_NINT 0x1B
#define ARG_STR 0x2B
#define MAX_COMMAND_TEXT 199

/* command_decode(packet_id, payload) -> ClientCommand | None: commands.decode_command's
 * reading of a client packet (bare; ARGINT/ARGNINT and a 16-bit magnitude; ARGSTR, a length
 * and that many bytes), or None for anything it does not turn into a valid ClientCommand
 * (a malformed argument), so that the Python decoder says why. */
static PyObject *command_decode(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    long command;
    Py_buffer view;
    if (packet_args(args, nargs, "command_decode", &command_layout, &command, &view) < 0)
        return NULL;
    const unsigned char *p = (const unsigned char *)view.buf;
    const Py_ssize_t n = view.len;
    PyObject *value = NULL, *text = NULL, *result = NULL;
    if (command < 0 || command > 0xFF) goto refuse;
    if (n > 0 && (p[0] == ARG_INT || p[0] == ARG_NINT)) {
        if (n < 3) goto refuse;
        const long magnitude = (long)(p[1] | p[2] << 8);
        const long v = p[0] == ARG_INT ? magnitude : -magnitude;
        if (v < -32768 || v > 32767) goto refuse;
        value = PyLong_FromLong(v);
        if (value == NULL) goto done;
    } else if (n > 0 && p[0] == ARG_STR) {
        if (n < 2 || p[1] > n - 2 || p[1] > MAX_COMMAND_TEXT) goto refuse;
        text = PyBytes_FromStringAndSize((const char *)p + 2, p[1]);
        if (text == NULL) goto done;
    } else if (n > 0) {
        goto refuse;
    }
    if (value == NULL) {
        Py_INCREF(Py_None);
        value = Py_None;
    }
    if (text == NULL) {
        Py_INCREF(Py_None);
        text = Py_None;
    }
    {
        PyObject *v[3] = {PyLong_FromLong(command), value, text};
        value = text = NULL;  /* record_new owns them now */
        result = record_new(&command_layout, v);
    }
    goto done;
refuse:
    Py_INCREF(Py_None);
    result = Py_None;
done:
    Py_XDECREF(value);
    Py_XDECREF(text);
    PyBuffer_Release(&view);
    return result;
}

static PyMethodDef methods[] = {
    {"checksum", (PyCFunction)checksum, METH_O, "The ARCOS checksum of a packet body."},
    {"frame", (PyCFunction)(void (*)(void))frame, METH_FASTCALL,
     "The wire bytes of a validated packet: frame(packet_id, payload)."},
    {"scan", (PyCFunction)(void (*)(void))scan, METH_FASTCALL,
     "The next decoder event in a buffer: scan(buf, pos, max_count) -> (code, idx, end)."},
    {"sip_frame", (PyCFunction)(void (*)(void))sip_frame, METH_FASTCALL,
     "The wire bytes of a SIP from its raw values (sip.sip_frame's layout)."},
    {"bind_frame", (PyCFunction)bind_frame, METH_O, "The record frames() builds: bind_frame(Frame)."},
    {"bind_command", (PyCFunction)bind_command, METH_O,
     "The record command_decode() builds: bind_command(ClientCommand)."},
    {"frames", (PyCFunction)(void (*)(void))frames, METH_FASTCALL,
     "The valid packets that follow one another from a position: frames(buf, pos, max_count)."},
    {"command_decode", (PyCFunction)(void (*)(void))command_decode, METH_FASTCALL,
     "The ClientCommand of a client packet, or None where the Python decoder would refuse it."},
    {"bind_sip", (PyCFunction)(void (*)(void))bind_sip, METH_FASTCALL,
     "The record types sip_decode builds: bind_sip(Sip, SonarReading, ARCOS, P2OS)."},
    {"sip_decode", (PyCFunction)(void (*)(void))sip_decode, METH_FASTCALL,
     "The Sip of a SIP body, or None where the Python decoder would refuse it."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT, "_framing", "ARCOS framing's byte work in C.", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__framing(void) { return PyModule_Create(&module_def); }
