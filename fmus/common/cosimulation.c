/*
 * cosimulation.c -- helpers shared by the FMI 2.0 and FMI 3.0 wrappers and the
 * models: instance creation, logging, the variable table, checked access to
 * the typed storage, and the RK4 step of the vehicle models.
 *
 * In the style of the Modelica Reference-FMUs (BSD-2-Clause).
 */

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

#define MESSAGE_BUFFER_SIZE 1024

static bool variableTableFits(ModelInstance *comp);

static const char *const typeNames[] = {
    "Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
    "Int64", "UInt64", "Boolean", "String", "Binary", "Enumeration",
};

static const uint32_t typeBases[] = {
    FLOAT64_VR_BASE, FLOAT32_VR_BASE, INT8_VR_BASE, UINT8_VR_BASE, INT16_VR_BASE, UINT16_VR_BASE,
    INT32_VR_BASE, UINT32_VR_BASE, INT64_VR_BASE, UINT64_VR_BASE, BOOLEAN_VR_BASE, STRING_VR_BASE,
    BINARY_VR_BASE, ENUMERATION_VR_BASE,
};

static const size_t typeSizes[] = {
    N_FLOAT64, N_FLOAT32, N_INT8, N_UINT8, N_INT16, N_UINT16, N_INT32, N_UINT32,
    N_INT64, N_UINT64, N_BOOLEAN, N_STRING, N_BINARY, N_ENUMERATION,
};

void logMessage(ModelInstance *comp, Status status, const char *category, const char *format, ...) {
    char message[MESSAGE_BUFFER_SIZE];
    va_list args;

    if (!comp || !comp->sink) {
        return;
    }
    /* Errors are always reported; everything else only with logging on. */
    if (status < Error && !comp->loggingOn) {
        return;
    }
    va_start(args, format);
    vsnprintf(message, sizeof(message), format, args);
    va_end(args);
    comp->sink(comp, status, category, message);
}

const char *variableName(VariableType type, uint32_t valueReference) {
    size_t i;
    for (i = 0; i < nModelVariables; i++) {
        if (modelVariables[i].valueReference == valueReference && modelVariables[i].type == type) {
            return modelVariables[i].name;
        }
    }
    return "?";
}

const ModelVariable *findVariable(ModelInstance *comp, uint32_t vr, VariableType type, VariableType alias,
                                  const char *function) {
    size_t i;
    for (i = 0; i < nModelVariables; i++) {
        const ModelVariable *variable = &modelVariables[i];
        if (variable->valueReference == vr && (variable->type == type || variable->type == alias)) {
            return variable;
        }
    }
    logMessage(comp, Error, "logStatusError", "%s: unknown %s value reference %u.", function, typeNames[type],
               (unsigned)vr);
    return NULL;
}

void *variableStorage(ModelInstance *comp, const ModelVariable *variable, size_t *elementSize) {
    const size_t index = variable->valueReference - typeBases[variable->type];
    ModelData *data = &comp->data;
    switch (variable->type) {
    case TypeFloat64: *elementSize = sizeof(double); return &data->float64[index];
    case TypeFloat32: *elementSize = sizeof(float); return &data->float32[index];
    case TypeInt8: *elementSize = sizeof(int8_t); return &data->int8[index];
    case TypeUInt8: *elementSize = sizeof(uint8_t); return &data->uint8[index];
    case TypeInt16: *elementSize = sizeof(int16_t); return &data->int16[index];
    case TypeUInt16: *elementSize = sizeof(uint16_t); return &data->uint16[index];
    case TypeInt32: *elementSize = sizeof(int32_t); return &data->int32[index];
    case TypeUInt32: *elementSize = sizeof(uint32_t); return &data->uint32[index];
    case TypeInt64: *elementSize = sizeof(int64_t); return &data->int64[index];
    case TypeUInt64: *elementSize = sizeof(uint64_t); return &data->uint64[index];
    case TypeBoolean: *elementSize = sizeof(bool); return &data->boolean[index];
    case TypeString: *elementSize = sizeof(char *); return &data->string[index];
    case TypeBinary: *elementSize = sizeof(uint8_t *); return &data->binary[index];
    case TypeEnumeration: *elementSize = sizeof(int64_t); return &data->enumeration[index];
    }
    *elementSize = 0;
    return NULL;
}

bool canSet(ModelInstance *comp, const ModelVariable *variable) {
    switch (variable->kind) {
    case KindInput:
        return true;
    case KindParameter:
        if (comp->state == Instantiated || comp->state == InitializationMode) {
            return true;
        }
        logMessage(comp, Error, "logStatusError",
                   "Parameter %s is fixed and cannot be set after initialization.", variable->name);
        return false;
    case KindStructuralParameter:
        logMessage(comp, Error, "logStatusError",
                   "Structural parameter %s cannot be set: this FMU has no configuration mode.", variable->name);
        return false;
    default:
        logMessage(comp, Error, "logStatusError", "Variable %s cannot be set (it is not an input or parameter).",
                   variable->name);
        return false;
    }
}

Status assignString(ModelInstance *comp, size_t index, const char *value) {
    size_t length;
    char *copy;
    if (!value) {
        logMessage(comp, Error, "logStatusError", "A String value must not be NULL.");
        return Error;
    }
    length = strlen(value);
    copy = (char *)malloc(length + 1);
    if (!copy) {
        logMessage(comp, Error, "logStatusError", "Out of memory for a String of %zu bytes.", length);
        return Error;
    }
    memcpy(copy, value, length + 1);
    free(comp->data.string[index]);
    comp->data.string[index] = copy;
    return OK;
}

Status assignBinary(ModelInstance *comp, size_t index, const uint8_t *value, size_t size) {
    uint8_t *copy = (uint8_t *)malloc(size > 0 ? size : 1);
    if (!copy) {
        logMessage(comp, Error, "logStatusError", "Out of memory for a Binary of %zu bytes.", size);
        return Error;
    }
    if (size > 0) {
        if (!value) {
            free(copy);
            logMessage(comp, Error, "logStatusError", "A Binary value of %zu bytes must not be NULL.", size);
            return Error;
        }
        memcpy(copy, value, size);
    }
    free(comp->data.binary[index]);
    comp->data.binary[index] = copy;
    comp->data.binarySize[index] = size;
    return OK;
}

ModelInstance *createInstance(const char *instanceName, void *environment, GenericFunction fmiLogger,
                              MessageSink sink, bool loggingOn) {
    ModelInstance *comp = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    size_t length;

    if (!comp) {
        return NULL;
    }
    if (!instanceName) {
        instanceName = "";
    }
    length = strlen(instanceName);
    comp->instanceName = (char *)malloc(length + 1);
    if (!comp->instanceName) {
        free(comp);
        return NULL;
    }
    memcpy(comp->instanceName, instanceName, length + 1);
    comp->environment = environment;
    comp->fmiLogger = fmiLogger;
    comp->sink = sink;
    comp->loggingOn = loggingOn;
    comp->state = Instantiated;
    comp->time = 0.0;
    if (!variableTableFits(comp)) {
        freeInstance(comp);
        return NULL;
    }
    setStartValues(comp);
    return comp;
}

void freeOwnedValues(ModelInstance *comp) {
    size_t i;
    for (i = 0; i < ALLOCATED(N_STRING); i++) {
        free(comp->data.string[i]);
        comp->data.string[i] = NULL;
    }
    for (i = 0; i < ALLOCATED(N_BINARY); i++) {
        free(comp->data.binary[i]);
        comp->data.binary[i] = NULL;
        comp->data.binarySize[i] = 0;
    }
}

void freeInstance(ModelInstance *comp) {
    if (!comp) {
        return;
    }
    freeOwnedValues(comp);
    free(comp->instanceName);
    free(comp);
}

Status getElements(ModelInstance *comp, const ModelVariable *variable, void *values, size_t nValues, size_t *index,
                   const char *function) {
    size_t elementSize;
    void *storage;
    if (*index + variable->count > nValues) {
        logMessage(comp, Error, "logStatusError", "%s: nValues (%zu) is too small for the value references given.",
                   function, nValues);
        return Error;
    }
    if (variable->kind == KindIndependent) {
        ((double *)values)[*index] = comp->time;
        *index += 1;
        return OK;
    }
    storage = variableStorage(comp, variable, &elementSize);
    memcpy((char *)values + *index * elementSize, storage, variable->count * elementSize);
    *index += variable->count;
    return OK;
}

Status setElements(ModelInstance *comp, const ModelVariable *variable, const void *values, size_t nValues,
                   size_t *index, const char *function) {
    size_t elementSize, i;
    void *storage;
    if (*index + variable->count > nValues) {
        logMessage(comp, Error, "logStatusError", "%s: nValues (%zu) is too small for the value references given.",
                   function, nValues);
        return Error;
    }
    if (!canSet(comp, variable)) {
        return Error;
    }
    storage = variableStorage(comp, variable, &elementSize);
    if (variable->type == TypeString) {
        const size_t first = variable->valueReference - STRING_VR_BASE;
        for (i = 0; i < variable->count; i++) {
            if (assignString(comp, first + i, ((const char *const *)values)[*index + i]) >= Error) {
                return Error;
            }
        }
    } else {
        memcpy(storage, (const char *)values + *index * elementSize, variable->count * elementSize);
    }
    *index += variable->count;
    return OK;
}

Status integrateStates(ModelInstance *comp, Derivatives f, uint32_t firstState, int n, uint32_t firstInput,
                       uint32_t lastInput, double h, int substeps) {
    double *real = comp->data.float64;
    const double hs = h / substeps;
    double x[MAX_STATES], k1[MAX_STATES], k2[MAX_STATES], k3[MAX_STATES], k4[MAX_STATES], xt[MAX_STATES];
    uint32_t vr;
    int i, k;

    if (n > MAX_STATES) {
        logMessage(comp, Error, "logStatusError", "Model error: %d states, at most %d.", n, MAX_STATES);
        return Error;
    }
    for (vr = firstInput; vr <= lastInput; vr++) {
        if (!isfinite(real[vr])) {
            logMessage(comp, Error, "logStatusError", "%s is not finite (%g) at t = %.9g s.",
                       variableName(TypeFloat64, vr), real[vr], comp->time);
            return Error;
        }
    }
    for (i = 0; i < n; i++) {
        x[i] = real[firstState + i];
    }
    for (k = 0; k < substeps; k++) {
        f(comp, x, k1);
        for (i = 0; i < n; i++) xt[i] = x[i] + hs / 2 * k1[i];
        f(comp, xt, k2);
        for (i = 0; i < n; i++) xt[i] = x[i] + hs / 2 * k2[i];
        f(comp, xt, k3);
        for (i = 0; i < n; i++) xt[i] = x[i] + hs * k3[i];
        f(comp, xt, k4);
        for (i = 0; i < n; i++) x[i] = x[i] + hs / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
    for (i = 0; i < n; i++) {
        if (!isfinite(x[i])) {
            logMessage(comp, Error, "logStatusError", "The state %s became non-finite in the step from t = %.9g s.",
                       variableName(TypeFloat64, firstState + (uint32_t)i), comp->time);
            return Error;
        }
        real[firstState + i] = x[i];
    }
    return OK;
}

/* The variable table must fit the storage that config.h declares (checked once per instance). */
static bool variableTableFits(ModelInstance *comp) {
    size_t i;
    for (i = 0; i < nModelVariables; i++) {
        const ModelVariable *variable = &modelVariables[i];
        const uint32_t base = typeBases[variable->type];
        if (variable->kind == KindIndependent) {
            continue;
        }
        if (variable->valueReference < base || variable->valueReference - base + variable->count > typeSizes[variable->type]) {
            logMessage(comp, Error, "logStatusError",
                       "Model error: %s (%s, value reference %u, %zu elements) does not fit N_%s in config.h.",
                       variable->name, typeNames[variable->type], (unsigned)variable->valueReference, variable->count,
                       typeNames[variable->type]);
            return false;
        }
    }
    return true;
}
