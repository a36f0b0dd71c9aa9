/* The free steps of sim_device.robot.DiffDriveRobot.advance_steps in C.
 *
 * A block of physics steps with constant targets: the accel-limited ramps, the discretised
 * eq. (1), the true pose and the odometry pose, step after step, for as long as each step's
 * end pose is provably clear of every wall by the robot's two free tests (inside the broad
 * phase's free disc, or within the clearance of the anchor pose). The first step that needs
 * more (a wall nearby, a new anchor, a refresh of the nearby segments) is left to Python,
 * which runs it from the same state.
 *
 * The float operations are the Python loop's, in the same order (build with
 * -ffp-contract=off), Python's float % included, so the poses are the same bits.
 * Units: mm, mm/s, rad, rad/s, s.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#include "pyfloat.h"

/* One rate-limited ramp step (robot._ramp). */
static double ramp(double cur, double target, double accel, double decel, double dt) {
    const int up = cur * target >= 0.0 && fabs(target) > fabs(cur);
    const double step = (up ? accel : decel) * dt;
    return fabs(target - cur) <= step ? target : cur + copysign(step, target - cur);
}

enum {
    A_N, A_DT, A_V, A_WR, A_W0, A_W1, A_WOUT, A_X, A_Y, A_TH, A_OX, A_OY, A_OTH, A_VT, A_WT,
    A_TA, A_TD, A_RA, A_RD, A_DYN, A_P00, A_P01, A_P10, A_P11, A_G0, A_G1, A_TRACK, A_LS, A_RS,
    A_OTRACK, A_NEAR_OK, A_NEAR_X, A_NEAR_Y, A_NEAR_MOVE, A_FREE, A_ANCHOR_OK, A_AX, A_AY,
    A_ATH, A_ACLEAR, A_REACH, A_MARGIN, A_POSES, A_COUNT
};

/* free_steps(n, dt, v, w_r, w0, w1, w_out, x, y, th, ox, oy, oth, v_t, w_t, ta, td, ra, rd,
 *            dyn, p00, p01, p10, p11, g0, g1, track, left_scale, right_scale, odo_track,
 *            near_ok, near_x, near_y, near_move, free_mm, anchor_ok, ax, ay, ath, anchor_clear,
 *            reach, margin, poses)
 * -> (steps done, v, w_r, w0, w1, w_out, x, y, th, ox, oy, oth, wheel_left, wheel_right);
 * each done step's true pose (x, y, th) is appended to the list ``poses``. */
static PyObject *free_steps(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != A_COUNT) {
        PyErr_Format(PyExc_TypeError, "free_steps takes %d arguments, got %zd", A_COUNT, nargs);
        return NULL;
    }
    const Py_ssize_t n = PyLong_AsSsize_t(args[A_N]);
    if (n == -1 && PyErr_Occurred()) return NULL;
    PyObject *poses = args[A_POSES];
    if (!PyList_Check(poses)) {
        PyErr_SetString(PyExc_TypeError, "poses must be a list");
        return NULL;
    }
    double a[A_COUNT];
    for (int k = A_DT; k < A_POSES; k++) {
        a[k] = PyFloat_AsDouble(args[k]);
        if (a[k] == -1.0 && PyErr_Occurred()) return NULL;
    }
    const double dt = a[A_DT], v_t = a[A_VT], w_t = a[A_WT];
    const double ta = a[A_TA], td = a[A_TD], ra = a[A_RA], rd = a[A_RD];
    const int dyn = a[A_DYN] != 0.0;
    const double p00 = a[A_P00], p01 = a[A_P01], p10 = a[A_P10], p11 = a[A_P11];
    const double g0 = a[A_G0], g1 = a[A_G1], track = a[A_TRACK];
    const double ls = a[A_LS], rs = a[A_RS], otrack = a[A_OTRACK];
    const int near_ok = a[A_NEAR_OK] != 0.0, anchor_ok = a[A_ANCHOR_OK] != 0.0;
    const double near_x = a[A_NEAR_X], near_y = a[A_NEAR_Y], near_move = a[A_NEAR_MOVE];
    const double free_mm = a[A_FREE], ax = a[A_AX], ay = a[A_AY], ath = a[A_ATH];
    const double aclear = a[A_ACLEAR], reach = a[A_REACH], margin = a[A_MARGIN];
    const double pi = M_PI, tau = 2.0 * M_PI;
    double v = a[A_V], w_r = a[A_WR], w0 = a[A_W0], w1 = a[A_W1], w_out = a[A_WOUT];
    double x = a[A_X], y = a[A_Y], th = a[A_TH], ox = a[A_OX], oy = a[A_OY], oth = a[A_OTH];
    double wheel_l = 0.0, wheel_r = 0.0;
    Py_ssize_t done = 0;
    for (; done < n; done++) {
        const double nv = ramp(v, v_t, ta, td, dt);
        const double nwr = ramp(w_r, w_t, ra, rd, dt);
        double nw0, nw1, nwo;
        if (dyn) {
            nw0 = p00 * w0 + p01 * w1 + g0 * nwr;
            nw1 = p10 * w0 + p11 * w1 + g1 * nwr;
            nwo = nw0;
        } else {
            nw0 = w0;
            nw1 = w1;
            nwo = nwr;
        }
        const double ds = nv * dt, dth = nwo * dt;
        const double half = 0.5 * dth * track;
        const double dl = ds - half, dr = ds + half;
        const double ds_mid = 0.5 * (dl + dr);
        const double dth_w = (dr - dl) / track;
        const double mid = th + 0.5 * dth_w;
        const double nx = x + ds_mid * cos(mid), ny = y + ds_mid * sin(mid);
        const double nth = py_mod(th + dth_w + pi, tau) - pi;
        /* the two free tests of advance_steps and _clear_of_walls; anything else is Python's */
        const double moved = hypot(nx - near_x, ny - near_y);
        int free = near_ok && !(moved > near_move) && moved < free_mm;
        if (!free && anchor_ok) {
            const double turn = py_mod(nth - ath + pi, tau) - pi;
            const double went = hypot(nx - ax, ny - ay) + reach * fabs(turn);
            free = went < aclear - margin;
        }
        if (!free) break;
        v = nv;
        w_r = nwr;
        w0 = nw0;
        w1 = nw1;
        w_out = nwo;
        x = nx;
        y = ny;
        th = nth;
        PyObject *pose = Py_BuildValue("(ddd)", x, y, th);
        if (pose == NULL) return NULL;
        const int failed = PyList_Append(poses, pose);
        Py_DECREF(pose);
        if (failed) return NULL;
        const double ml = dl * ls, mr = dr * rs;
        const double ods = 0.5 * (ml + mr);
        const double odth = (mr - ml) / otrack;
        const double omid = oth + 0.5 * odth;
        ox = ox + ods * cos(omid);
        oy = oy + ods * sin(omid);
        oth = py_mod(oth + odth + pi, tau) - pi;
        wheel_l = ml / dt;
        wheel_r = mr / dt;
    }
    return Py_BuildValue("(nddddddddddddd)", done, v, w_r, w0, w1, w_out, x, y, th, ox, oy, oth,
                         wheel_l, wheel_r);
}

static PyMethodDef steps_methods[] = {
    {"free_steps", (PyCFunction)(void (*)(void))free_steps, METH_FASTCALL,
     "Run the free steps of a block in C; see sim_device/_steps.c."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef steps_module = {
    PyModuleDef_HEAD_INIT, "_steps", "DiffDriveRobot.advance_steps's free steps in C (same bits).",
    -1, steps_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__steps(void) { return PyModule_Create(&steps_module); }
