/* CPython entry points of the fused CPU soft-DTW kernels (vecsim._softdtw_kernel).
 *
 * The fused form of the recursion in vecsim/softdtw.py: same layout, same algorithm, but each
 * cell of B pairs is a few SIMD instructions instead of a dozen tensor operations. Buffers are
 * passed as raw addresses (tensor.data_ptr()) of contiguous tensors that the caller allocated
 * and keeps alive; the GIL is released while a kernel runs, so chunks of pairs can run on
 * threads. Built with -O3 -ffast-math so that exp/log vectorise through glibc's libmvec; the
 * borders are large finite numbers, never inf, so fast-math's finite-math assumption holds. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#define REAL double
#define SFX(name) name##_f64
#include "_softdtw_kernel.h"
#undef REAL
#undef SFX
#define REAL float
#define SFX(name) name##_f32
#include "_softdtw_kernel.h"
#undef REAL
#undef SFX

/* forward(is_double, xt, yr, t1, t2, d, nb, inv_gamma, big, rd, keep, out) */
static PyObject *py_forward(PyObject *self, PyObject *args)
{
    int is_double, t1, t2, d, keep;
    unsigned long long xt, yr, rd, out;
    long long nb;
    double inv_gamma, big;
    if (!PyArg_ParseTuple(args, "pKKiiiLddKpK", &is_double, &xt, &yr, &t1, &t2, &d, &nb,
                          &inv_gamma, &big, &rd, &keep, &out))
        return NULL;
    void *cost = malloc((size_t)nb * (is_double ? sizeof(double) : sizeof(float)));
    if (cost == NULL) return PyErr_NoMemory();
    Py_BEGIN_ALLOW_THREADS
    if (is_double)
        forward_f64((const double *)xt, (const double *)yr, t1, t2, d, nb, inv_gamma, big,
                    (double *)rd, keep, (double *)out, (double *)cost);
    else
        forward_f32((const float *)xt, (const float *)yr, t1, t2, d, nb, (float)inv_gamma,
                    (float)big, (float *)rd, keep, (float *)out, (float *)cost);
    Py_END_ALLOW_THREADS
    free(cost);
    Py_RETURN_NONE;
}

/* backward(is_double, xt, yr, t1, t2, d, nb, inv_gamma, rd, grad_x, grad_yr, work) */
static PyObject *py_backward(PyObject *self, PyObject *args)
{
    int is_double, t1, t2, d;
    unsigned long long xt, yr, rd, gx, gy, work;
    long long nb;
    double inv_gamma;
    if (!PyArg_ParseTuple(args, "pKKiiiLdKKKK", &is_double, &xt, &yr, &t1, &t2, &d, &nb,
                          &inv_gamma, &rd, &gx, &gy, &work))
        return NULL;
    void *cost = malloc((size_t)nb * (is_double ? sizeof(double) : sizeof(float)));
    if (cost == NULL) return PyErr_NoMemory();
    Py_BEGIN_ALLOW_THREADS
    if (is_double)
        backward_f64((const double *)xt, (const double *)yr, t1, t2, d, nb, inv_gamma,
                     (const double *)rd, (double *)gx, (double *)gy, (double *)work, (double *)cost);
    else
        backward_f32((const float *)xt, (const float *)yr, t1, t2, d, nb, (float)inv_gamma,
                     (const float *)rd, (float *)gx, (float *)gy, (float *)work, (float *)cost);
    Py_END_ALLOW_THREADS
    free(cost);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"forward", py_forward, METH_VARARGS, "Soft-DTW recursion over diagonals (see vecsim/softdtw.py)."},
    {"backward", py_backward, METH_VARARGS, "Expected-alignment backward pass (see vecsim/softdtw.py)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_softdtw_kernel",
                                    "Fused CPU soft-DTW kernels.", -1, methods};

PyMODINIT_FUNC PyInit__softdtw_kernel(void) { return PyModule_Create(&module); }
