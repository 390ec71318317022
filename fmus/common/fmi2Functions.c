/*
 * fmi2Functions.c -- FMI 2.0 co-simulation interface over model.h.
 *
 * In the style of the Modelica Reference-FMUs (BSD-2-Clause). Every function
 * of fmi2Functions.h is exported; model exchange, FMU state and derivative
 * functions are not supported and return fmi2Error with a logged message.
 */

#include <math.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

#define COMP(c) ((ModelInstance *)(c))

static void fmi2Sink(ModelInstance *comp, Status status, const char *category, const char *message) {
    fmi2CallbackLogger logger = (fmi2CallbackLogger)comp->fmiLogger;
    if (logger) {
        logger(comp->environment, comp->instanceName, (fmi2Status)status, category, message);
    }
}

static fmi2Status unsupported(fmi2Component c, const char *function) {
    if (c) {
        logMessage(COMP(c), Error, "logStatusError", "%s is not supported by this FMU.", function);
    }
    return fmi2Error;
}

static fmi2Status finish(ModelInstance *comp, Status status) {
    if (status >= Error) {
        comp->state = Failed;
    }
    return (fmi2Status)status;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    if (!c) {
        return fmi2Error;
    }
    COMP(c)->loggingOn = loggingOn ? true : false;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    ModelInstance *comp;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->logger) {
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                          "This FMU supports co-simulation only.");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, INSTANTIATION_TOKEN) != 0) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                          "The GUID does not match the one of this FMU.");
        return NULL;
    }
    comp = createInstance(instanceName, functions->componentEnvironment, (GenericFunction)functions->logger,
                          fmi2Sink, loggingOn ? true : false);
    return (fmi2Component)comp;
}

void fmi2FreeInstance(fmi2Component c) { freeInstance(COMP(c)); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!c) {
        return fmi2Error;
    }
    if (COMP(c)->state != Instantiated) {
        logMessage(COMP(c), Error, "logStatusError", "fmi2SetupExperiment is only allowed after instantiation.");
        return fmi2Error;
    }
    COMP(c)->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    if (!c) {
        return fmi2Error;
    }
    if (COMP(c)->state != Instantiated) {
        logMessage(COMP(c), Error, "logStatusError", "fmi2EnterInitializationMode is only allowed after instantiation.");
        return fmi2Error;
    }
    COMP(c)->state = InitializationMode;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Status status;
    if (!c) {
        return fmi2Error;
    }
    if (COMP(c)->state != InitializationMode) {
        logMessage(COMP(c), Error, "logStatusError", "fmi2ExitInitializationMode is only allowed in initialization mode.");
        return fmi2Error;
    }
    status = initialize(COMP(c));
    if (status < Error) {
        COMP(c)->state = StepMode;
    }
    return finish(COMP(c), status);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    if (!c) {
        return fmi2Error;
    }
    COMP(c)->state = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    if (!c) {
        return fmi2Error;
    }
    COMP(c)->state = Instantiated;
    COMP(c)->time = 0.0;
    freeOwnedValues(COMP(c));
    setStartValues(COMP(c));
    return fmi2OK;
}

/* Typed access. FMI 2.0 has no arrays: every value reference is one value. Real is
   Float64, Integer is Int32 or an Enumeration (stored as int64), Boolean is an int
   (fmi2Boolean) over bool storage, String is copied into owned memory. */

static const ModelVariable *scalar(ModelInstance *comp, fmi2ValueReference vr, VariableType type, VariableType alias,
                                   const char *function) {
    const ModelVariable *variable = findVariable(comp, vr, type, alias, function);
    if (variable && variable->count != 1) {
        logMessage(comp, Error, "logStatusError", "%s: %s is an array (FMI 2.0 has none).", function, variable->name);
        return NULL;
    }
    return variable;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    size_t i, index = 0;
    if (!c) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        const ModelVariable *variable = scalar(COMP(c), vr[i], TypeFloat64, TypeFloat64, "fmi2GetReal");
        if (!variable || getElements(COMP(c), variable, value, nvr, &index, "fmi2GetReal") >= Error) {
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    size_t i, elementSize;
    if (!c) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        const ModelVariable *variable = scalar(COMP(c), vr[i], TypeInt32, TypeEnumeration, "fmi2GetInteger");
        const void *storage;
        if (!variable) {
            return fmi2Error;
        }
        storage = variableStorage(COMP(c), variable, &elementSize);
        value[i] = variable->type == TypeInt32 ? (fmi2Integer)(*(const int32_t *)storage)
                                               : (fmi2Integer)(*(const int64_t *)storage);
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    size_t i, elementSize;
    if (!c) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        const ModelVariable *variable = scalar(COMP(c), vr[i], TypeBoolean, TypeBoolean, "fmi2GetBoolean");
        if (!variable) {
            return fmi2Error;
        }
        value[i] = *(const bool *)variableStorage(COMP(c), variable, &elementSize) ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    size_t i, index = 0;
    if (!c) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        const ModelVariable *variable = scalar(COMP(c), vr[i], TypeString, TypeString, "fmi2GetString");
        if (!variable || getElements(COMP(c), variable, (void *)value, nvr, &index, "fmi2GetString") >= Error) {
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    size_t i, index = 0;
    if (!c) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        const ModelVariable *variable = scalar(COMP(c), vr[i], TypeFloat64, TypeFloat64, "fmi2SetReal");
        if (!variable || setElements(COMP(c), variable, value, nvr, &index, "fmi2SetReal") >= Error) {
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    size_t i, elementSize;
    if (!c) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        const ModelVariable *variable = scalar(COMP(c), vr[i], TypeInt32, TypeEnumeration, "fmi2SetInteger");
        void *storage;
        if (!variable || !canSet(COMP(c), variable)) {
            return fmi2Error;
        }
        storage = variableStorage(COMP(c), variable, &elementSize);
        if (variable->type == TypeInt32) {
            *(int32_t *)storage = (int32_t)value[i];
        } else {
            *(int64_t *)storage = (int64_t)value[i];
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    size_t i, elementSize;
    if (!c) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        const ModelVariable *variable = scalar(COMP(c), vr[i], TypeBoolean, TypeBoolean, "fmi2SetBoolean");
        if (!variable || !canSet(COMP(c), variable)) {
            return fmi2Error;
        }
        *(bool *)variableStorage(COMP(c), variable, &elementSize) = value[i] != fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    size_t i, index = 0;
    if (!c) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        const ModelVariable *variable = scalar(COMP(c), vr[i], TypeString, TypeString, "fmi2SetString");
        if (!variable || setElements(COMP(c), variable, (const void *)value, nvr, &index, "fmi2SetString") >= Error) {
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate;
    return unsupported(c, "fmi2GetFMUstate");
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    (void)FMUstate;
    return unsupported(c, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate;
    return unsupported(c, "fmi2FreeFMUstate");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    return unsupported(c, "fmi2SerializeFMUstate");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

/* Model exchange: not supported. */

fmi2Status fmi2EnterEventMode(fmi2Component c) { return unsupported(c, "fmi2EnterEventMode"); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    (void)eventInfo;
    return unsupported(c, "fmi2NewDiscreteStates");
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return unsupported(c, "fmi2EnterContinuousTimeMode"); }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return unsupported(c, "fmi2CompletedIntegratorStep");
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    return unsupported(c, "fmi2SetTime");
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return unsupported(c, "fmi2SetContinuousStates");
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives;
    (void)nx;
    return unsupported(c, "fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    (void)ni;
    return unsupported(c, "fmi2GetEventIndicators");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return unsupported(c, "fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal;
    (void)nx;
    return unsupported(c, "fmi2GetNominalsOfContinuousStates");
}

/* Co-simulation. */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    return nvr == 0 ? fmi2OK : unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    return nvr == 0 ? fmi2OK : unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    ModelInstance *comp = COMP(c);
    Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!comp) {
        return fmi2Error;
    }
    if (comp->state != StepMode) {
        logMessage(comp, Error, "logStatusError", "fmi2DoStep is only allowed after initialization (and not after an error).");
        return fmi2Error;
    }
    if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize)) {
        logMessage(comp, Error, "logStatusError", "The communication step size must be positive and finite, got %g.",
                   communicationStepSize);
        return finish(comp, Error);
    }
    comp->time = currentCommunicationPoint;
    status = doStep(comp, communicationStepSize);
    if (status < Error) {
        comp->time = currentCommunicationPoint + communicationStepSize;
    }
    return finish(comp, status);
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (c && s == fmi2LastSuccessfulTime) {
        *value = COMP(c)->time;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetRealStatus for this status kind");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}
