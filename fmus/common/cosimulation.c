/*
 * cosimulation.c -- helpers shared by the FMI 2.0 and FMI 3.0 wrappers:
 * instance creation, logging and checked access to the variables.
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
    setStartValues(comp);
    return comp;
}

void freeInstance(ModelInstance *comp) {
    if (!comp) {
        return;
    }
    free(comp->instanceName);
    free(comp);
}

static bool canSet(ModelInstance *comp, VariableKind kind, const char *name) {
    switch (kind) {
    case KindInput:
        return true;
    case KindParameter:
        if (comp->state == Instantiated || comp->state == InitializationMode) {
            return true;
        }
        logMessage(comp, Error, "logStatusError",
                   "Parameter %s is fixed and cannot be set after initialization.", name);
        return false;
    default:
        logMessage(comp, Error, "logStatusError", "Variable %s cannot be set (it is not an input or parameter).", name);
        return false;
    }
}

Status setFloat64Value(ModelInstance *comp, uint32_t vr, double value) {
    if (vr >= N_REALS) {
        logMessage(comp, Error, "logStatusError", "Unknown Float64 value reference %u.", (unsigned)vr);
        return Error;
    }
    if (!canSet(comp, realKinds[vr], realNames[vr])) {
        return Error;
    }
    comp->data.real[vr] = value;
    return OK;
}

Status getFloat64Value(ModelInstance *comp, uint32_t vr, double *value) {
    if (vr >= N_REALS) {
        logMessage(comp, Error, "logStatusError", "Unknown Float64 value reference %u.", (unsigned)vr);
        return Error;
    }
    *value = (vr == 0) ? comp->time : comp->data.real[vr];
    return OK;
}

Status setInt32Value(ModelInstance *comp, uint32_t vr, int32_t value) {
    uint32_t index = vr - INTEGER_VR_BASE;
    if (vr < INTEGER_VR_BASE || N_INTEGERS == 0 || index >= (uint32_t)N_INTEGERS_ALLOCATED) {
        logMessage(comp, Error, "logStatusError", "Unknown Int32 value reference %u.", (unsigned)vr);
        return Error;
    }
    if (!canSet(comp, integerKinds[index], integerNames[index])) {
        return Error;
    }
    comp->data.integer[index] = value;
    return OK;
}

Status getInt32Value(ModelInstance *comp, uint32_t vr, int32_t *value) {
    uint32_t index = vr - INTEGER_VR_BASE;
    if (vr < INTEGER_VR_BASE || N_INTEGERS == 0 || index >= (uint32_t)N_INTEGERS_ALLOCATED) {
        logMessage(comp, Error, "logStatusError", "Unknown Int32 value reference %u.", (unsigned)vr);
        return Error;
    }
    *value = comp->data.integer[index];
    return OK;
}
