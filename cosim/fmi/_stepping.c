/* cosim.fmi._stepping: master steps of FMI 2.0 instances in one C call.
 *
 * The raw layer under cosim/fmi/master.py's System.step_until (as FMPy keeps the C API in a layer of its
 * own): for a system whose every instance is an FMI 2.0 FMU stepping at the master step, without
 * connections or observers, the master steps are nothing but fmi2DoStep calls in order, and
 * step_fmi2 makes them from C instead of one Python call each. Each call gets what the Python
 * layer passes: the communication point t_ns / 1e9 and the step h_ns / 1e9 as float64 (an int64
 * of nanoseconds converted exactly below 2**53, as Python converts it), and the instance's
 * noSetFMUStatePriorToCurrentPoint. The first status past fmi2Warning stops it: the Python layer
 * handles that instance's status as its own call would, and goes on from there.
 *
 * The GIL is released around the calls, as ctypes releases it around each: an FMU's logger callback
 * (a ctypes callback) takes it back while it runs.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

/* fmi2Status fmi2DoStep(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean) */
typedef int (*fmi2DoStepTYPE)(void *, double, double, int);

#define FMI2_WARNING 1

/* step_fmi2(instances, t0_ns, h_ns, steps) -> (steps done, failing instance or -1, its status)
 *
 * instances: a tuple of (fmi2DoStep address, component address, noSetFMUStatePriorToCurrentPoint),
 * in the master's order. Master step k (0-based) calls every instance at t0_ns + k h_ns. On a status
 * past fmi2Warning from instance i in step k it returns (k, i, status): instances before i made
 * step k, i and those after it did not finish it. */
static PyObject *step_fmi2(PyObject *self, PyObject *args) {
    PyObject *instances;
    long long t0_ns, h_ns, steps;
    if (!PyArg_ParseTuple(args, "O!LLL", &PyTuple_Type, &instances, &t0_ns, &h_ns, &steps)) return NULL;
    Py_ssize_t n = PyTuple_GET_SIZE(instances);
    if (n < 1 || h_ns <= 0 || steps < 0) {
        PyErr_SetString(PyExc_ValueError, "step_fmi2: at least one instance, a positive step and steps >= 0");
        return NULL;
    }
    /* the last communication point must stay an exact float64 (below 2**53 ns, 104 days) */
    if (t0_ns < 0 || steps > ((1LL << 53) - t0_ns) / h_ns) {
        PyErr_SetString(PyExc_ValueError, "step_fmi2: the steps reach past 2**53 ns");
        return NULL;
    }
    fmi2DoStepTYPE *functions = PyMem_Malloc((size_t)n * sizeof(fmi2DoStepTYPE));
    void **components = PyMem_Malloc((size_t)n * sizeof(void *));
    int *no_set_prior = PyMem_Malloc((size_t)n * sizeof(int));
    PyObject *result = NULL;
    if (functions == NULL || components == NULL || no_set_prior == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        unsigned long long function, component;
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(instances, i), "KKi", &function, &component, &no_set_prior[i]))
            goto done;
        if (!function || !component) {
            PyErr_Format(PyExc_ValueError, "step_fmi2: instance %zd has no fmi2DoStep or no component", i);
            goto done;
        }
        functions[i] = (fmi2DoStepTYPE)(uintptr_t)function;
        components[i] = (void *)(uintptr_t)component;
    }
    double h = (double)h_ns / 1e9;
    long long k = 0;
    Py_ssize_t failed = -1;
    int status = 0;
    Py_BEGIN_ALLOW_THREADS /* (as ctypes releases it around each call; a logger callback takes it back) */
    for (; k < steps && failed < 0; k++) {
        double t = (double)(t0_ns + k * h_ns) / 1e9;
        for (Py_ssize_t i = 0; i < n; i++) {
            status = functions[i](components[i], t, h, no_set_prior[i]);
            if (status > FMI2_WARNING) {
                failed = i;
                break;
            }
        }
    }
    Py_END_ALLOW_THREADS
    result = failed < 0 ? Py_BuildValue("Lni", steps, failed, 0) : Py_BuildValue("Lni", k - 1, failed, status);
done:
    PyMem_Free(functions);
    PyMem_Free(components);
    PyMem_Free(no_set_prior);
    return result;
}

static PyMethodDef methods[] = {
    {"step_fmi2", step_fmi2, METH_VARARGS,
     "step_fmi2(instances, t0_ns, h_ns, steps) -> (steps done, failing instance or -1, its status)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "cosim.fmi._stepping",
                                    "Master steps of FMI 2.0 instances in one C call.", -1, methods,
                                    NULL, NULL, NULL, NULL};

/* The layer's interface version: cosim/fmi/native.py refuses a build of another one (a checkout updated
 * without `make setup`). Raise it with any change of a function's arguments or results. */
#define STEPPING_VERSION 1

PyMODINIT_FUNC PyInit__stepping(void) {
    PyObject *m = PyModule_Create(&module);
    if (m != NULL && PyModule_AddIntConstant(m, "VERSION", STEPPING_VERSION) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
