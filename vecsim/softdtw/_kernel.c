/* CPython entry points of the fused CPU soft-DTW kernels (vecsim.softdtw._kernel).
 *
 * The fused form of the recursion in vecsim/softdtw/metric.py: same layout, same algorithm, but each
 * cell of B pairs is a few SIMD instructions instead of a dozen tensor operations. Buffers are
 * passed as raw addresses (tensor.data_ptr()) of contiguous tensors that the caller allocated
 * and keeps alive; a call splits its pairs over POSIX threads of its own, without the GIL.
 * Built with -O3 -ffast-math; exp and log are inline polynomials (in the header) so that the
 * cell loops vectorise whole; the borders are large finite numbers, never inf, so fast-math's
 * finite-math assumption holds. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <pthread.h>
#include <stdlib.h>
#if defined(__SSE2__)
#include <xmmintrin.h>
#endif

/* Pairs are run in blocks of BLOCK: one block's recursion rows, series and scratch stay in the
 * core's L1 and L2 caches, where a whole wide batch would stream through memory
 * (CFLAGS=-DBLOCK=n builds another size; 16 to 128 measured alike on the env workload). */
#ifndef BLOCK
#define BLOCK 64
#endif

/* EXP_FLOOR: exponents are clamped from below there (the borders and far-apart pairs give any
 * negative number down to -1e300). Below it exp() is zero to the type's precision in every sum
 * it enters (1 + exp(-700) == 1 in double), and above it the inline exp stays a normal number. */

#define REAL double
#define SFX(name) name##_f64
#define EXP_FLOOR (-700.0)
#define IS_DOUBLE 1
#include "_kernel.h"
#undef REAL
#undef SFX
#undef EXP_FLOOR
#undef IS_DOUBLE
#define REAL float
#define SFX(name) name##_f32
#define EXP_FLOOR (-80.0f)
#define IS_DOUBLE 0
#include "_kernel.h"
#undef REAL
#undef SFX
#undef EXP_FLOOR
#undef IS_DOUBLE

/* Subnormal numbers (expected alignments far from the path decay through them) cost the CPU a
 * hundred cycles an operation; they are flushed to zero while a kernel runs (FTZ and DAZ), and
 * the caller's floating-point mode is restored afterwards. A value under 2e-308 (1e-38 in float)
 * changes no sum it enters. */
#if defined(__SSE2__)
#define FLUSH_SUBNORMALS_BEGIN unsigned int saved_csr = _mm_getcsr(); _mm_setcsr(saved_csr | 0x8040);
#define FLUSH_SUBNORMALS_END _mm_setcsr(saved_csr);
#else
#define FLUSH_SUBNORMALS_BEGIN
#define FLUSH_SUBNORMALS_END
#endif

/* One job: a kernel over pairs [q0, q1) of arrays whose rows hold ld pairs. Jobs of one call
 * share the arrays and run on POSIX threads, one range of whole blocks each, without the GIL. */
enum { FORWARD, BACKWARD, VALUE_AND_GRAD };

typedef struct {
    int kind, is_double, t1, t2, d, keep, failed;
    long long q0, q1, ld;
    double inv_gamma, big;
    char *xt, *yr, *rd, *out, *gx, *gy, *work; /* base addresses; rd, work: FORWARD/BACKWARD only */
} Job;

#define RUN_TYPED(REAL, SFX_)                                                                      \
    do {                                                                                           \
        const size_t n_rd = (size_t)(j->t1 + j->t2 + 1) * (j->t1 + 1) * BLOCK;                     \
        const size_t n_work = (size_t)4 * (j->t1 + 2) * BLOCK;                                     \
        REAL *scratch = malloc((BLOCK + (j->kind == VALUE_AND_GRAD ? n_rd + n_work : 0)) * sizeof(REAL)); \
        if (scratch == NULL) { j->failed = 1; break; }                                             \
        REAL *cost = scratch, *rd_block = scratch + BLOCK, *work_block = rd_block + n_rd;          \
        for (long long q0 = j->q0; q0 < j->q1; q0 += BLOCK) {                                      \
            const long long n = j->q1 - q0 < BLOCK ? j->q1 - q0 : BLOCK;                           \
            const REAL *xt = (const REAL *)j->xt + q0, *yr = (const REAL *)j->yr + q0;             \
            if (j->kind == FORWARD)                                                                \
                forward_##SFX_(xt, yr, j->t1, j->t2, j->d, n, j->ld, j->ld, (REAL)j->inv_gamma,    \
                               (REAL)j->big, (REAL *)j->rd + q0, j->keep, (REAL *)j->out + q0, cost); \
            else if (j->kind == BACKWARD)                                                          \
                backward_##SFX_(xt, yr, j->t1, j->t2, j->d, n, j->ld, j->ld, (REAL)j->inv_gamma,   \
                                (const REAL *)j->rd + q0, (REAL *)j->gx + q0, (REAL *)j->gy + q0,  \
                                (REAL *)j->work + q0, cost);                                       \
            else {                                                                                 \
                forward_##SFX_(xt, yr, j->t1, j->t2, j->d, n, j->ld, BLOCK, (REAL)j->inv_gamma,    \
                               (REAL)j->big, rd_block, 1, (REAL *)j->out + q0, cost);              \
                backward_##SFX_(xt, yr, j->t1, j->t2, j->d, n, j->ld, BLOCK, (REAL)j->inv_gamma,   \
                                rd_block, (REAL *)j->gx + q0, (REAL *)j->gy + q0, work_block, cost); \
            }                                                                                      \
        }                                                                                          \
        free(scratch);                                                                             \
    } while (0)

static void *run_job(void *arg)
{
    Job *j = arg;
    FLUSH_SUBNORMALS_BEGIN /* the floating-point mode belongs to each thread */
    if (j->is_double)
        RUN_TYPED(double, f64);
    else
        RUN_TYPED(float, f32);
    FLUSH_SUBNORMALS_END
    return NULL;
}

#define MAX_THREADS 64

/* Split [0, nb) into up to n_threads ranges of whole blocks; run the first on this thread and
 * the others on new threads (a thread that cannot start runs here). 0 on success. */
static int run_jobs(const Job *proto, long long nb, int n_threads)
{
    const long long blocks = (nb + BLOCK - 1) / BLOCK;
    int n = n_threads < 1 ? 1 : (n_threads > MAX_THREADS ? MAX_THREADS : n_threads);
    if (n > blocks) n = (int)(blocks > 0 ? blocks : 1);
    Job jobs[MAX_THREADS];
    pthread_t threads[MAX_THREADS];
    int started[MAX_THREADS] = {0};
    for (int k = 0; k < n; k++) {
        jobs[k] = *proto;
        jobs[k].q0 = blocks * k / n * BLOCK;
        jobs[k].q1 = k == n - 1 ? nb : blocks * (k + 1) / n * BLOCK;
    }
    Py_BEGIN_ALLOW_THREADS
    for (int k = 1; k < n; k++) started[k] = pthread_create(&threads[k], NULL, run_job, &jobs[k]) == 0;
    run_job(&jobs[0]);
    for (int k = 1; k < n; k++) {
        if (started[k])
            pthread_join(threads[k], NULL);
        else
            run_job(&jobs[k]);
    }
    Py_END_ALLOW_THREADS
    for (int k = 0; k < n; k++)
        if (jobs[k].failed) return -1;
    return 0;
}

static PyObject *finish(int status)
{
    if (status != 0) return PyErr_NoMemory();
    Py_RETURN_NONE;
}

/* Addresses are tensor.data_ptr() of contiguous tensors the caller allocated and keeps alive. */

/* forward(is_double, xt, yr, t1, t2, d, nb, inv_gamma, big, rd, keep, out, n_threads) */
static PyObject *py_forward(PyObject *self, PyObject *args)
{
    Job job = {.kind = FORWARD};
    unsigned long long xt, yr, rd, out;
    long long nb;
    int n_threads;
    if (!PyArg_ParseTuple(args, "pKKiiiLddKpKi", &job.is_double, &xt, &yr, &job.t1, &job.t2, &job.d,
                          &nb, &job.inv_gamma, &job.big, &rd, &job.keep, &out, &n_threads))
        return NULL;
    job.ld = nb;
    job.xt = (char *)xt, job.yr = (char *)yr, job.rd = (char *)rd, job.out = (char *)out;
    return finish(run_jobs(&job, nb, n_threads));
}

/* backward(is_double, xt, yr, t1, t2, d, nb, inv_gamma, rd, grad_x, grad_yr, work, n_threads) */
static PyObject *py_backward(PyObject *self, PyObject *args)
{
    Job job = {.kind = BACKWARD};
    unsigned long long xt, yr, rd, gx, gy, work;
    long long nb;
    int n_threads;
    if (!PyArg_ParseTuple(args, "pKKiiiLdKKKKi", &job.is_double, &xt, &yr, &job.t1, &job.t2, &job.d,
                          &nb, &job.inv_gamma, &rd, &gx, &gy, &work, &n_threads))
        return NULL;
    job.ld = nb;
    job.xt = (char *)xt, job.yr = (char *)yr, job.rd = (char *)rd;
    job.gx = (char *)gx, job.gy = (char *)gy, job.work = (char *)work;
    return finish(run_jobs(&job, nb, n_threads));
}

/* value_and_grad(is_double, xt, yr, t1, t2, d, nb, inv_gamma, big, out, grad_x, grad_yr,
 * n_threads): forward and backward block by block, each block's recursion in scratch of its own
 * (written and read back while in cache; only a block's worth is ever stored). */
static PyObject *py_value_and_grad(PyObject *self, PyObject *args)
{
    Job job = {.kind = VALUE_AND_GRAD};
    unsigned long long xt, yr, out, gx, gy;
    long long nb;
    int n_threads;
    if (!PyArg_ParseTuple(args, "pKKiiiLddKKKi", &job.is_double, &xt, &yr, &job.t1, &job.t2, &job.d,
                          &nb, &job.inv_gamma, &job.big, &out, &gx, &gy, &n_threads))
        return NULL;
    job.ld = nb;
    job.xt = (char *)xt, job.yr = (char *)yr, job.out = (char *)out, job.gx = (char *)gx, job.gy = (char *)gy;
    return finish(run_jobs(&job, nb, n_threads));
}

static PyMethodDef methods[] = {
    {"forward", py_forward, METH_VARARGS, "Soft-DTW recursion over diagonals (see vecsim/softdtw/metric.py)."},
    {"backward", py_backward, METH_VARARGS, "Expected-alignment backward pass (see vecsim/softdtw/metric.py)."},
    {"value_and_grad", py_value_and_grad, METH_VARARGS, "Values and gradients of pairs, block by block."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "Fused CPU soft-DTW kernels.", -1, methods};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
