/* controllers.backends.newton_kkt._loop: the Newton iterations and the sensitivity step of the Riccati path in C.
 *
 * The raw layer under controllers/backends/newton_kkt/solver.py (as acados runs its SQP loop in C
 * around the generated functions): NewtonLoop.run does what NewtonKktSolver._iterate_python and
 * _backtrack do -- call the generated Newton step until its KKT error is within the acceptance
 * threshold, with the non-monotone backtracking line search along the Newton direction -- in the
 * same float64 operations in the same order, so a solve is the same to the bit; SensitivityStep.run
 * does what NewtonKktSolver._sensitivity_move does. It is built with
 * -ffp-contract=off (setup.py): a fused multiply-add would round once where numpy rounds twice.
 *
 * The generated functions are CasADi's C functions (controllers/codegen.py), called through the
 * addresses of the function and of its work arrays that the Python layer passes in; their flat
 * input and output buffers come in as float64 buffers, held for the loop's lifetime and checked
 * once, at construction, against every offset the loop reads or writes.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

/* CasADi's calling convention: int f(const casadi_real **arg, casadi_real **res, casadi_int *iw,
 * casadi_real *w, int mem), casadi_int being long long (controllers/codegen.py loads it so). */
typedef int (*casadi_function)(const double **, double **, long long *, double *, int);

typedef struct {
    casadi_function f;
    const double **arg;
    double **res;
    long long *iw;
    double *w;
    double *counter; /* NULL, or [calls, seconds] this loop adds its calls to (the bench's breakdown) */
} Generated;

/* The loop keeps at most this many reference errors (LINE_SEARCH_MEMORY of the Python layer). */
#define MAX_MEMORY 64

/* What both types hold for their lifetime: the owners (kept alive: the Python functions holding the work
 * arrays, the libraries and the counters) and the float64 buffers, each held once it is taken. */
#define MAX_BUFFERS 5

typedef struct {
    PyObject *owners;
    Py_buffer views[MAX_BUFFERS];
    int held[MAX_BUFFERS];
    double *buf[MAX_BUFFERS];
    Py_ssize_t size[MAX_BUFFERS]; /* in doubles; 0 for a buffer not taken */
} Holdings;

enum { NEWTON_IN, NEWTON_OUT, RESIDUAL_IN, RESIDUAL_OUT, CURRENT };

typedef struct {
    PyObject_HEAD
    Holdings h;
    Generated newton, residual;
    int has_residual;
    /* Newton step: iterate and active set in the input, iterate (state), error, checksum, next masks in
     * the output; residual: point, p, error, checksum, next masks. */
    Py_ssize_t n_y_lam_g, masks_at, n_masks, p_at, n_p, n_state, error_at, checksum_at, next_masks_at;
    Py_ssize_t r_p_at, r_error_at, r_checksum_at, r_next_masks_at;
    double max_error;
    int memory, trials;
    int ready; /* set by a successful __init__ only: run() refuses a loop made without one */
} NewtonLoop;

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* One call of a generated function: 0 on success (CasADi's return code otherwise), timed when asked. */
static int call(Generated *g) {
    if (g->counter == NULL) return g->f(g->arg, g->res, g->iw, g->w, 0);
    double start = now_s();
    int status = g->f(g->arg, g->res, g->iw, g->w, 0);
    g->counter[1] += now_s() - start;
    g->counter[0] += 1.0;
    return status;
}

static int parse_generated(PyObject *spec, Generated *g, const char *type, const char *what) {
    unsigned long long f, arg, res, iw, w;
    if (!PyArg_ParseTuple(spec, "KKKKK", &f, &arg, &res, &iw, &w)) return 0;
    if (!f || !arg || !res || !iw || !w) {
        PyErr_Format(PyExc_ValueError, "%s: the %s function or a work array has no address", type, what);
        return 0;
    }
    g->f = (casadi_function)(uintptr_t)f;
    g->arg = (const double **)(uintptr_t)arg;
    g->res = (double **)(uintptr_t)res;
    g->iw = (long long *)(uintptr_t)iw;
    g->w = (double *)(uintptr_t)w;
    g->counter = NULL;
    return 1;
}

/* Keep `owners` alive with the object; a TypeError for an object initialised already. */
static int claim(Holdings *h, PyObject *owners, const char *type) {
    if (h->owners != NULL) {
        PyErr_Format(PyExc_TypeError, "%s: already initialised", type);
        return 0;
    }
    Py_INCREF(owners);
    h->owners = owners;
    return 1;
}

/* Hold `obj`'s buffer as buffer `which` (a writable C-contiguous float64 buffer, else a ValueError naming it). */
static int hold(Holdings *h, int which, PyObject *obj, const char *type, const char *what) {
    Py_buffer *view = &h->views[which];
    if (PyObject_GetBuffer(obj, view, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return 0;
    h->held[which] = 1;
    if (view->itemsize != sizeof(double) || view->format == NULL || strcmp(view->format, "d") != 0) {
        PyErr_Format(PyExc_ValueError, "%s: the %s buffer must be float64", type, what);
        return 0;
    }
    h->buf[which] = (double *)view->buf;
    h->size[which] = view->len / (Py_ssize_t)sizeof(double);
    return 1;
}

/* Give back every buffer held and the owners (the types' dealloc). */
static void release(Holdings *h) {
    for (int i = 0; i < MAX_BUFFERS; i++)
        if (h->held[i]) PyBuffer_Release(&h->views[i]);
    Py_CLEAR(h->owners);
}

/* Whether [at, at + n) lies in a buffer of `size` doubles; a one-line ValueError naming it when not. */
static int within_size(Py_ssize_t size, Py_ssize_t at, Py_ssize_t n, const char *type, const char *what) {
    if (at < 0 || n < 0 || at + n > size) {
        PyErr_Format(PyExc_ValueError, "%s: %s [%zd, %zd) is outside its buffer of %zd", type, what, at, at + n, size);
        return 0;
    }
    return 1;
}

static int within(NewtonLoop *self, int which, Py_ssize_t at, Py_ssize_t n, const char *what) {
    return within_size(self->h.size[which], at, n, "NewtonLoop", what);
}

static int check_layout(NewtonLoop *self) {
    if (!(within(self, NEWTON_IN, 0, self->n_y_lam_g, "the Newton input's iterate") &&
          within(self, NEWTON_IN, self->masks_at, self->n_masks, "the Newton input's active set") &&
          within(self, NEWTON_IN, self->p_at, self->n_p, "the Newton input's p") &&
          within(self, NEWTON_OUT, 0, self->n_state, "the Newton output's iterate") &&
          within(self, NEWTON_OUT, self->error_at, 1, "the Newton output's error") &&
          within(self, NEWTON_OUT, self->checksum_at, 1, "the Newton output's checksum") &&
          within(self, NEWTON_OUT, self->next_masks_at, self->n_masks, "the Newton output's next active set")))
        return 0;
    if (self->n_y_lam_g > self->n_state) {
        PyErr_SetString(PyExc_ValueError, "NewtonLoop: the iterate (y, lam_g) is longer than the state");
        return 0;
    }
    if (self->memory < 1 || self->memory > MAX_MEMORY || self->trials < 0) {
        PyErr_Format(PyExc_ValueError, "NewtonLoop: the line search's memory must be 1..%d and its trials >= 0",
                     MAX_MEMORY);
        return 0;
    }
    if (!self->has_residual) return 1;
    return within(self, RESIDUAL_IN, 0, self->n_state, "the residual's point") &&
           within(self, RESIDUAL_IN, self->r_p_at, self->n_p, "the residual's p") &&
           within(self, RESIDUAL_OUT, self->r_error_at, 1, "the residual's error") &&
           within(self, RESIDUAL_OUT, self->r_checksum_at, 1, "the residual's checksum") &&
           within(self, RESIDUAL_OUT, self->r_next_masks_at, self->n_masks, "the residual's next active set") &&
           within(self, CURRENT, 0, self->n_state, "the line search's current iterate");
}

/* The address of a call counter (a float64 array of 2 the owners keep alive); NULL for None. */
static double *counter_of(PyObject *obj, const char *type) {
    if (obj == Py_None) return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(obj, &view, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    double *at = NULL;
    if (view.len == 2 * (Py_ssize_t)sizeof(double) && view.format != NULL && strcmp(view.format, "d") == 0)
        at = (double *)view.buf;
    else
        PyErr_Format(PyExc_ValueError, "%s: a call counter must be a float64 array of 2", type);
    PyBuffer_Release(&view);
    return at;
}

static void loop_dealloc(NewtonLoop *self) {
    release(&self->h);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* NewtonLoop(newton, newton_in, newton_out, residual, residual_in, residual_out, current, layout,
 *            line_search, counters, owners)
 *
 * newton, residual: (function, arg, res, iw, w) addresses (residual None: no line search);
 * layout: (n_y_lam_g, masks_at, n_masks, p_at, n_p, n_state, error_at, checksum_at, next_masks_at,
 *          r_p_at, r_error_at, r_checksum_at, r_next_masks_at);
 * line_search: (max_error, memory, trials); counters: (newton, residual) float64 arrays of 2 or None;
 * owners: any object, kept alive with the loop: what holds the work arrays, the libraries and the counters. */
static int loop_init(NewtonLoop *self, PyObject *args, PyObject *kwargs) {
    PyObject *newton, *newton_in, *newton_out, *residual, *residual_in, *residual_out, *current, *layout;
    PyObject *line_search, *counters, *owners;
    static char *keywords[] = {"newton", "newton_in", "newton_out", "residual", "residual_in", "residual_out",
                               "current", "layout", "line_search", "counters", "owners", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOOOOOOOOOO", keywords, &newton, &newton_in, &newton_out,
                                     &residual, &residual_in, &residual_out, &current, &layout, &line_search,
                                     &counters, &owners))
        return -1;
    if (!claim(&self->h, owners, "NewtonLoop")) return -1;
    if (!parse_generated(newton, &self->newton, "NewtonLoop", "Newton step")) return -1;
    self->has_residual = residual != Py_None;
    if (self->has_residual && !parse_generated(residual, &self->residual, "NewtonLoop", "residual")) return -1;
    if (!PyArg_ParseTuple(layout, "nnnnnnnnnnnnn", &self->n_y_lam_g, &self->masks_at, &self->n_masks, &self->p_at,
                          &self->n_p, &self->n_state, &self->error_at, &self->checksum_at, &self->next_masks_at,
                          &self->r_p_at, &self->r_error_at, &self->r_checksum_at, &self->r_next_masks_at))
        return -1;
    if (!PyArg_ParseTuple(line_search, "dii", &self->max_error, &self->memory, &self->trials)) return -1;
    Holdings *h = &self->h;
    const char *type = "NewtonLoop";
    if (!hold(h, NEWTON_IN, newton_in, type, "Newton input") || !hold(h, NEWTON_OUT, newton_out, type, "Newton output"))
        return -1;
    if (self->has_residual && (!hold(h, RESIDUAL_IN, residual_in, type, "residual input") ||
                               !hold(h, RESIDUAL_OUT, residual_out, type, "residual output") ||
                               !hold(h, CURRENT, current, type, "current iterate")))
        return -1;
    if (!check_layout(self)) return -1;
    PyObject *newton_counter, *residual_counter;
    if (!PyArg_ParseTuple(counters, "OO", &newton_counter, &residual_counter)) return -1;
    self->newton.counter = counter_of(newton_counter, "NewtonLoop");
    if (PyErr_Occurred()) return -1;
    if (self->has_residual) {
        self->residual.counter = counter_of(residual_counter, "NewtonLoop");
        if (PyErr_Occurred()) return -1;
    }
    self->ready = 1;
    return 0;
}

/* A shorter step along the Newton direction that lowers the KKT error (NewtonKktSolver._backtrack):
 * 1 and the new (error, current iterate) if one does, 0 if none does, -1 if the residual failed. */
static int backtrack(NewtonLoop *self, double *cur_err, long *trials) {
    double *in = self->h.buf[NEWTON_IN], *out = self->h.buf[NEWTON_OUT];
    double *r_in = self->h.buf[RESIDUAL_IN], *r_out = self->h.buf[RESIDUAL_OUT], *cur = self->h.buf[CURRENT];
    Py_ssize_t n = self->n_state;
    memcpy(r_in + self->r_p_at, in + self->p_at, (size_t)self->n_p * sizeof(double));
    double alpha = 0.5;
    for (int t = 0; t < self->trials; t++) {
        for (Py_ssize_t i = 0; i < n; i++) {
            /* (numpy's order: direction = out - cur; trial = direction * alpha; trial += cur) */
            double step = (out[i] - cur[i]) * alpha;
            r_in[i] = step + cur[i];
        }
        if (call(&self->residual) != 0) return -1;
        *trials += 1;
        double error = r_out[self->r_error_at];
        if (error <= (1.0 - 1e-4 * alpha) * *cur_err && isfinite(r_out[self->r_checksum_at])) {
            memcpy(in, r_in, (size_t)self->n_y_lam_g * sizeof(double));
            memcpy(in + self->masks_at, r_out + self->r_next_masks_at, (size_t)self->n_masks * sizeof(double));
            memcpy(cur, r_in, (size_t)n * sizeof(double));
            *cur_err = error;
            return 1;
        }
        alpha *= 0.5;
    }
    return 0;
}

typedef struct {
    int ok;
    long iterations, trials;
    double error;
} Outcome;

/* NewtonKktSolver._iterate_python's loop, without the GIL (it touches no Python object): 0, or -1 when a
 * residual evaluation failed. */
static int iterate(NewtonLoop *self, double accept, double then, int line_search, long max_iter, Outcome *o) {
    double *in = self->h.buf[NEWTON_IN], *out = self->h.buf[NEWTON_OUT];
    double cur_err = INFINITY, recent[MAX_MEMORY];
    long n_recent = 0;
    int memory = self->memory;
    o->ok = 0, o->iterations = 0, o->trials = 0, o->error = NAN;
    for (long k = 1; k <= max_iter; k++) {
        o->iterations = k;
        if (call(&self->newton) != 0) break;
        double err = o->error = out[self->error_at];
        if (err <= accept) {
            o->ok = isfinite(out[self->checksum_at]);
            break;
        }
        if (!isfinite(err)) break;
        accept = then;
        if (line_search) {
            if (n_recent > 0 && cur_err <= self->max_error) {
                long first = n_recent > memory ? n_recent - memory : 0;
                double reference = recent[first % memory];
                for (long j = first + 1; j < n_recent; j++)
                    if (recent[j % memory] > reference) reference = recent[j % memory];
                if (err >= reference) {
                    int moved = backtrack(self, &cur_err, &o->trials);
                    if (moved < 0) return -1;
                    if (moved) {
                        recent[n_recent % memory] = cur_err;
                        n_recent++;
                        continue;
                    }
                }
            }
            cur_err = err;
            memcpy(self->h.buf[CURRENT], out, (size_t)self->n_state * sizeof(double));
            recent[n_recent % memory] = cur_err;
            n_recent++;
        }
        memcpy(in, out, (size_t)self->n_y_lam_g * sizeof(double));
        memcpy(in + self->masks_at, out + self->next_masks_at, (size_t)self->n_masks * sizeof(double));
    }
    return 0;
}

/* run(accept, then, line_search, max_iter) -> (converged, iterations, error, line-search trials)
 *
 * `accept` is the first iteration's threshold, `then` the later ones'; a failed Newton step ends the
 * loop unconverged (the caller hands the solve on), a failed residual raises RuntimeError(trials so
 * far) (the Python layer raises it as its own call does). The GIL is released meanwhile, as ctypes
 * releases it around each call. */
static PyObject *loop_run(NewtonLoop *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "run(accept, then, line_search, max_iter) takes 4 arguments");
        return NULL;
    }
    if (!self->ready) {
        PyErr_SetString(PyExc_ValueError, "NewtonLoop.run: the loop was not initialised");
        return NULL;
    }
    double accept = PyFloat_AsDouble(args[0]), then = PyFloat_AsDouble(args[1]);
    int line_search = PyObject_IsTrue(args[2]);
    long max_iter = PyLong_AsLong(args[3]);
    if (PyErr_Occurred()) return NULL;
    if (line_search && !self->has_residual) {
        PyErr_SetString(PyExc_ValueError, "run: a line search needs the residual function");
        return NULL;
    }
    Outcome o;
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = iterate(self, accept, then, line_search, max_iter, &o);
    Py_END_ALLOW_THREADS
    if (status < 0) {
        PyObject *counts = Py_BuildValue("(l)", o.trials);
        if (counts != NULL) PyErr_SetObject(PyExc_RuntimeError, counts);
        Py_XDECREF(counts);
        return NULL;
    }
    return Py_BuildValue("Nldl", PyBool_FromLong(o.ok), o.iterations, o.error, o.trials);
}

static PyMethodDef loop_methods[] = {
    {"run", (PyCFunction)(void (*)(void))loop_run, METH_FASTCALL,
     "run(accept, then, line_search, max_iter) -> (converged, iterations, error, line-search trials)"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject NewtonLoopType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "controllers.backends.newton_kkt._loop.NewtonLoop",
    .tp_basicsize = sizeof(NewtonLoop),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The Newton iterations of one generated Newton step, with its line search, in C.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)loop_init,
    .tp_dealloc = (destructor)loop_dealloc,
    .tp_methods = loop_methods,
};

/* ---- the sensitivity step ------------------------------------------------------------------------- */

enum { SENSITIVITY_IN, SENSITIVITY_OUT };

typedef struct {
    PyObject_HEAD
    Holdings h;
    Generated step;
    /* input: p, the carry (p_prev, y, lam_g, lam_u); output: the carry, checksum, the move's max-norm */
    Py_ssize_t p_at, n_p, carry_at, n_carry, out_carry_at, checksum_at, move_at;
    int ready; /* set by a successful __init__ only */
} SensitivityStep;

static void step_dealloc(SensitivityStep *self) {
    release(&self->h);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* SensitivityStep(step, step_in, step_out, layout, counter, owners)
 *
 * step: (function, arg, res, iw, w) addresses; layout: (p_at, n_p, carry_at, n_carry, out_carry_at,
 * checksum_at, move_at); counter: a float64 array of 2 or None; owners: kept alive with the step. */
static int step_init(SensitivityStep *self, PyObject *args, PyObject *kwargs) {
    PyObject *step, *step_in, *step_out, *layout, *counter, *owners;
    static char *keywords[] = {"step", "step_in", "step_out", "layout", "counter", "owners", NULL};
    const char *type = "SensitivityStep";
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOOOOO", keywords, &step, &step_in, &step_out, &layout, &counter,
                                     &owners))
        return -1;
    if (!claim(&self->h, owners, type)) return -1;
    if (!parse_generated(step, &self->step, type, "sensitivity step")) return -1;
    if (!PyArg_ParseTuple(layout, "nnnnnnn", &self->p_at, &self->n_p, &self->carry_at, &self->n_carry,
                          &self->out_carry_at, &self->checksum_at, &self->move_at))
        return -1;
    if (!hold(&self->h, SENSITIVITY_IN, step_in, type, "input") ||
        !hold(&self->h, SENSITIVITY_OUT, step_out, type, "output"))
        return -1;
    Py_ssize_t n_in = self->h.size[SENSITIVITY_IN], n_out = self->h.size[SENSITIVITY_OUT];
    if (!(within_size(n_in, self->p_at, self->n_p, type, "the input's p") &&
          within_size(n_in, self->carry_at, self->n_carry, type, "the input's carry") &&
          within_size(n_out, self->out_carry_at, self->n_carry, type, "the output's carry") &&
          within_size(n_out, self->checksum_at, 1, type, "the output's checksum") &&
          within_size(n_out, self->move_at, 1, type, "the output's move")))
        return -1;
    self->step.counter = counter_of(counter, type);
    if (PyErr_Occurred()) return -1;
    self->ready = 1;
    return 0;
}

/* run(p, max_move) -> bool: NewtonKktSolver._sensitivity_move -- p into the input, one call, and the
 * moved carry back into the input when the move is finite and at most max_move (True); False when
 * the call failed or the move is rejected (the carry then stays). */
static PyObject *step_run(SensitivityStep *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "run(p, max_move) takes 2 arguments");
        return NULL;
    }
    if (!self->ready) {
        PyErr_SetString(PyExc_ValueError, "SensitivityStep.run: the step was not initialised");
        return NULL;
    }
    double max_move = PyFloat_AsDouble(args[1]);
    if (max_move == -1.0 && PyErr_Occurred()) return NULL;
    Py_buffer p;
    if (PyObject_GetBuffer(args[0], &p, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (p.itemsize != sizeof(double) || p.format == NULL || strcmp(p.format, "d") != 0 ||
        p.len != self->n_p * (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_ValueError, "SensitivityStep.run: p must be %zd float64", self->n_p);
        PyBuffer_Release(&p);
        return NULL;
    }
    double *in = self->h.buf[SENSITIVITY_IN], *out = self->h.buf[SENSITIVITY_OUT];
    memcpy(in + self->p_at, p.buf, (size_t)p.len);
    PyBuffer_Release(&p);
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = call(&self->step);
    Py_END_ALLOW_THREADS
    if (status != 0 || !isfinite(out[self->checksum_at]) || out[self->move_at] > max_move) Py_RETURN_FALSE;
    memcpy(in + self->carry_at, out + self->out_carry_at, (size_t)self->n_carry * sizeof(double));
    Py_RETURN_TRUE;
}

static PyMethodDef step_methods[] = {
    {"run", (PyCFunction)(void (*)(void))step_run, METH_FASTCALL,
     "run(p, max_move) -> whether the step from the kept factors was taken"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject SensitivityStepType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "controllers.backends.newton_kkt._loop.SensitivityStep",
    .tp_basicsize = sizeof(SensitivityStep),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The sensitivity step on the kept factors, with its acceptance test, in C.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)step_init,
    .tp_dealloc = (destructor)step_dealloc,
    .tp_methods = step_methods,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "controllers.backends.newton_kkt._loop",
                                    "The Riccati path's Newton iterations, line search and sensitivity step, in C.", -1, NULL};

/* The layer's interface version: controllers/backends/newton_kkt/native.py refuses a build of another one
 * (a checkout updated without `make setup`). Raise it with any change of the arguments or results. */
#define LOOP_VERSION 1

PyMODINIT_FUNC PyInit__loop(void) {
    if (PyType_Ready(&NewtonLoopType) < 0 || PyType_Ready(&SensitivityStepType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    if (PyModule_AddType(m, &NewtonLoopType) < 0 || PyModule_AddType(m, &SensitivityStepType) < 0 ||
        PyModule_AddIntConstant(m, "VERSION", LOOP_VERSION) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
