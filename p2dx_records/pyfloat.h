/* Python's float rules that C twins of Python code need to give the same bits. */
#ifndef P2DX_PYFLOAT_H
#define P2DX_PYFLOAT_H

#include <math.h>

/* Python's float modulo x % y: the result takes the sign of the divisor. */
static inline double py_mod(double x, double y) {
    double mod = fmod(x, y);
    if (mod != 0.0) {
        if ((y < 0.0) != (mod < 0.0)) mod += y;
    } else {
        mod = copysign(0.0, y);
    }
    return mod;
}

#endif
