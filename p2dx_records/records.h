/* Building the frozen, slotted dataclass records of p2dx_records.quick_init from C without
 * running their Python __init__.
 *
 * A record type's fields are its __dataclass_fields__, in order; each is stored in a slot, a
 * member descriptor at a fixed offset in the instance. record_layout() reads those offsets once
 * (checking that the type is such a record); record_new() allocates an instance and stores the
 * values in its slots, which is what the generated __init__ does through the same descriptors.
 * It does not run __post_init__: a C caller uses it only for values that are valid by
 * construction (decoded from fixed-width fields, or computed as the Python does) and the tests
 * hold its records equal to the Python ones.
 */
#ifndef P2DX_RECORDS_H
#define P2DX_RECORDS_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>

#define RECORD_MAX_FIELDS 40

typedef struct {
    PyTypeObject *type; /* a strong reference */
    Py_ssize_t n_fields;
    Py_ssize_t offsets[RECORD_MAX_FIELDS];
} RecordLayout;

/* Read the slot offsets of the record type ``type`` into ``lay``; 0, or -1 with TypeError when
 * it is not a slotted dataclass whose every field is an object slot. */
static int record_layout(RecordLayout *lay, PyObject *type) {
    lay->type = NULL;
    lay->n_fields = 0;
    if (!PyType_Check(type)) {
        PyErr_SetString(PyExc_TypeError, "a record layout needs a class");
        return -1;
    }
    PyObject *fields = PyObject_GetAttrString(type, "__dataclass_fields__");
    if (fields == NULL || !PyDict_Check(fields)) {
        Py_XDECREF(fields);
        PyErr_Format(PyExc_TypeError, "%R is not a dataclass", type);
        return -1;
    }
    Py_ssize_t pos = 0, i = 0;
    PyObject *name, *field;
    int ok = 0;
    while (PyDict_Next(fields, &pos, &name, &field)) {
        if (i >= RECORD_MAX_FIELDS) {
            PyErr_Format(PyExc_TypeError, "%R has more than %d fields", type, RECORD_MAX_FIELDS);
            goto done;
        }
        PyObject *descr = PyObject_GetAttr(type, name);
        if (descr == NULL) {
            PyErr_Clear();  /* a field without a class attribute: no slot */
            PyErr_Format(PyExc_TypeError, "%R.%U is not an object slot", type, name);
            goto done;
        }
        if (!Py_IS_TYPE(descr, &PyMemberDescr_Type)
            || ((PyMemberDescrObject *)descr)->d_member->type != T_OBJECT_EX) {
            Py_DECREF(descr);
            PyErr_Format(PyExc_TypeError, "%R.%U is not an object slot", type, name);
            goto done;
        }
        lay->offsets[i++] = ((PyMemberDescrObject *)descr)->d_member->offset;
        Py_DECREF(descr);
    }
    lay->n_fields = i;
    Py_INCREF(type);
    lay->type = (PyTypeObject *)type;
    ok = 1;
done:
    Py_DECREF(fields);
    return ok ? 0 : -1;
}

/* A new record of ``lay``'s type holding ``values`` (n_fields of them, in field order; the
 * references are stolen, and all released on failure). NULL values mean an error is set. */
static PyObject *record_new(const RecordLayout *lay, PyObject **values) {
    const Py_ssize_t n = lay->n_fields;
    for (Py_ssize_t i = 0; i < n; i++) {
        if (values[i] == NULL) {
            for (Py_ssize_t j = 0; j < n; j++) Py_XDECREF(values[j]);
            return NULL;
        }
    }
    PyObject *obj = lay->type->tp_alloc(lay->type, 0);
    if (obj == NULL) {
        for (Py_ssize_t j = 0; j < n; j++) Py_DECREF(values[j]);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) *(PyObject **)((char *)obj + lay->offsets[i]) = values[i];
    return obj;
}

static void record_layout_clear(RecordLayout *lay) {
    Py_CLEAR(lay->type);
    lay->n_fields = 0;
}

#endif
