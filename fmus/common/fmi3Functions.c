/*
 * fmi3Functions.c -- FMI 3.0 co-simulation interface over model.h.
 *
 * In the style of the Modelica Reference-FMUs (BSD-2-Clause). Every function
 * of fmi3Functions.h is exported; model exchange, scheduled execution, event
 * mode, clocks, FMU state and derivative functions are not supported and
 * return fmi3Error with a logged message.
 */

#include <math.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model.h"

#define COMP(c) ((ModelInstance *)(c))

static void fmi3Sink(ModelInstance *comp, Status status, const char *category, const char *message) {
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)comp->fmiLogger;
    (void)category;
    if (logger) {
        logger(comp->environment, (fmi3Status)status, category, message);
    }
}

static fmi3Status unsupported(fmi3Instance c, const char *function) {
    if (c) {
        logMessage(COMP(c), Error, "logStatusError", "%s is not supported by this FMU.", function);
    }
    return fmi3Error;
}

static fmi3Status finish(ModelInstance *comp, Status status) {
    if (status >= Error) {
        comp->state = Failed;
    }
    return (fmi3Status)status;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories;
    (void)categories;
    if (!instance) {
        return fmi3Error;
    }
    COMP(instance)->loggingOn = loggingOn ? true : false;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessageCallback) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    if (logMessageCallback) {
        logMessageCallback(instanceEnvironment, fmi3Error, "logStatusError", "This FMU supports co-simulation only.");
    }
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessageCallback,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (!logMessageCallback) {
        return NULL;
    }
    if (eventModeUsed) {
        logMessageCallback(instanceEnvironment, fmi3Error, "logStatusError", "This FMU has no event mode.");
        return NULL;
    }
    if (!instantiationToken || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        logMessageCallback(instanceEnvironment, fmi3Error, "logStatusError",
                           "The instantiation token does not match the one of this FMU.");
        return NULL;
    }
    return (fmi3Instance)createInstance(instanceName, instanceEnvironment, (GenericFunction)logMessageCallback, fmi3Sink,
                                        loggingOn ? true : false);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessageCallback,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessageCallback) {
        logMessageCallback(instanceEnvironment, fmi3Error, "logStatusError", "This FMU supports co-simulation only.");
    }
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { freeInstance(COMP(instance)); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!instance) {
        return fmi3Error;
    }
    if (COMP(instance)->state != Instantiated) {
        logMessage(COMP(instance), Error, "logStatusError",
                   "fmi3EnterInitializationMode is only allowed after instantiation.");
        return fmi3Error;
    }
    COMP(instance)->time = startTime;
    COMP(instance)->state = InitializationMode;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Status status;
    if (!instance) {
        return fmi3Error;
    }
    if (COMP(instance)->state != InitializationMode) {
        logMessage(COMP(instance), Error, "logStatusError",
                   "fmi3ExitInitializationMode is only allowed in initialization mode.");
        return fmi3Error;
    }
    status = initialize(COMP(instance));
    if (status < Error) {
        COMP(instance)->state = StepMode;
    }
    return finish(COMP(instance), status);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return unsupported(instance, "fmi3EnterEventMode"); }

fmi3Status fmi3Terminate(fmi3Instance instance) {
    if (!instance) {
        return fmi3Error;
    }
    COMP(instance)->state = Terminated;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    if (!instance) {
        return fmi3Error;
    }
    COMP(instance)->state = Instantiated;
    COMP(instance)->time = 0.0;
    freeOwnedValues(COMP(instance));
    setStartValues(COMP(instance));
    return fmi3OK;
}

/* Typed access: one value-reference loop each way, per type (arrays take `count` values each). */
static fmi3Status checkValueCount(ModelInstance *comp, size_t index, size_t nValues, const char *function) {
    if (index != nValues) {
        logMessage(comp, Error, "logStatusError",
                   "%s: nValues must equal the number of values the value references hold (%zu), got %zu.", function,
                   index, nValues);
        return fmi3Error;
    }
    return fmi3OK;
}

#define VARIABLES_GET(NAME, TYPE, VARIABLE_TYPE, ALIAS)                                                          \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                    TYPE values[], size_t nValues) {                                                          \
        size_t i, index = 0;                                                                                  \
        if (!instance) {                                                                                      \
            return fmi3Error;                                                                                 \
        }                                                                                                     \
        for (i = 0; i < nValueReferences; i++) {                                                              \
            const ModelVariable *variable =                                                                   \
                findVariable(COMP(instance), valueReferences[i], VARIABLE_TYPE, ALIAS, #NAME);                \
            if (!variable || getElements(COMP(instance), variable, values, nValues, &index, #NAME) >= Error) { \
                return fmi3Error;                                                                             \
            }                                                                                                 \
        }                                                                                                     \
        return checkValueCount(COMP(instance), index, nValues, #NAME);                                        \
    }

#define VARIABLES_SET(NAME, TYPE, VARIABLE_TYPE, ALIAS)                                                          \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                    const TYPE values[], size_t nValues) {                                                    \
        size_t i, index = 0;                                                                                  \
        if (!instance) {                                                                                      \
            return fmi3Error;                                                                                 \
        }                                                                                                     \
        for (i = 0; i < nValueReferences; i++) {                                                              \
            const ModelVariable *variable =                                                                   \
                findVariable(COMP(instance), valueReferences[i], VARIABLE_TYPE, ALIAS, #NAME);                \
            if (!variable || setElements(COMP(instance), variable, values, nValues, &index, #NAME) >= Error) { \
                return fmi3Error;                                                                             \
            }                                                                                                 \
        }                                                                                                     \
        return checkValueCount(COMP(instance), index, nValues, #NAME);                                        \
    }

VARIABLES_GET(fmi3GetFloat32, fmi3Float32, TypeFloat32, TypeFloat32)
VARIABLES_GET(fmi3GetFloat64, fmi3Float64, TypeFloat64, TypeFloat64)
VARIABLES_GET(fmi3GetInt8, fmi3Int8, TypeInt8, TypeInt8)
VARIABLES_GET(fmi3GetUInt8, fmi3UInt8, TypeUInt8, TypeUInt8)
VARIABLES_GET(fmi3GetInt16, fmi3Int16, TypeInt16, TypeInt16)
VARIABLES_GET(fmi3GetUInt16, fmi3UInt16, TypeUInt16, TypeUInt16)
VARIABLES_GET(fmi3GetInt32, fmi3Int32, TypeInt32, TypeInt32)
VARIABLES_GET(fmi3GetUInt32, fmi3UInt32, TypeUInt32, TypeUInt32)
VARIABLES_GET(fmi3GetInt64, fmi3Int64, TypeInt64, TypeEnumeration)
VARIABLES_GET(fmi3GetUInt64, fmi3UInt64, TypeUInt64, TypeUInt64)
VARIABLES_GET(fmi3GetBoolean, fmi3Boolean, TypeBoolean, TypeBoolean)
VARIABLES_GET(fmi3GetString, fmi3String, TypeString, TypeString)

VARIABLES_SET(fmi3SetFloat32, fmi3Float32, TypeFloat32, TypeFloat32)
VARIABLES_SET(fmi3SetFloat64, fmi3Float64, TypeFloat64, TypeFloat64)
VARIABLES_SET(fmi3SetInt8, fmi3Int8, TypeInt8, TypeInt8)
VARIABLES_SET(fmi3SetUInt8, fmi3UInt8, TypeUInt8, TypeUInt8)
VARIABLES_SET(fmi3SetInt16, fmi3Int16, TypeInt16, TypeInt16)
VARIABLES_SET(fmi3SetUInt16, fmi3UInt16, TypeUInt16, TypeUInt16)
VARIABLES_SET(fmi3SetInt32, fmi3Int32, TypeInt32, TypeInt32)
VARIABLES_SET(fmi3SetUInt32, fmi3UInt32, TypeUInt32, TypeUInt32)
VARIABLES_SET(fmi3SetInt64, fmi3Int64, TypeInt64, TypeEnumeration)
VARIABLES_SET(fmi3SetUInt64, fmi3UInt64, TypeUInt64, TypeUInt64)
VARIABLES_SET(fmi3SetBoolean, fmi3Boolean, TypeBoolean, TypeBoolean)
VARIABLES_SET(fmi3SetString, fmi3String, TypeString, TypeString)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    ModelInstance *comp = COMP(instance);
    size_t i, k, index = 0;
    if (!comp) {
        return fmi3Error;
    }
    for (i = 0; i < nValueReferences; i++) {
        const ModelVariable *variable = findVariable(comp, valueReferences[i], TypeBinary, TypeBinary, "fmi3GetBinary");
        if (!variable) {
            return fmi3Error;
        }
        if (index + variable->count > nValues) {
            logMessage(comp, Error, "logStatusError", "fmi3GetBinary: nValues (%zu) is too small.", nValues);
            return fmi3Error;
        }
        for (k = 0; k < variable->count; k++, index++) {
            const size_t element = variable->valueReference - BINARY_VR_BASE + k;
            values[index] = comp->data.binary[element];
            valueSizes[index] = comp->data.binarySize[element];
        }
    }
    return checkValueCount(comp, index, nValues, "fmi3GetBinary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    ModelInstance *comp = COMP(instance);
    size_t i, k, index = 0;
    if (!comp) {
        return fmi3Error;
    }
    for (i = 0; i < nValueReferences; i++) {
        const ModelVariable *variable = findVariable(comp, valueReferences[i], TypeBinary, TypeBinary, "fmi3SetBinary");
        if (!variable || !canSet(comp, variable)) {
            return fmi3Error;
        }
        if (index + variable->count > nValues) {
            logMessage(comp, Error, "logStatusError", "fmi3SetBinary: nValues (%zu) is too small.", nValues);
            return fmi3Error;
        }
        for (k = 0; k < variable->count; k++, index++) {
            const size_t element = variable->valueReference - BINARY_VR_BASE + k;
            if (assignBinary(comp, element, values[index], valueSizes[index]) >= Error) {
                return fmi3Error;
            }
        }
    }
    return checkValueCount(comp, index, nValues, "fmi3SetBinary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    return nValueReferences == 0 ? fmi3OK : unsupported(instance, "fmi3GetClock (no clocks)");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    return nValueReferences == 0 ? fmi3OK : unsupported(instance, "fmi3SetClock (no clocks)");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference;
    (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    (void)FMUState;
    return unsupported(instance, "fmi3GetFMUState");
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    (void)FMUState;
    return unsupported(instance, "fmi3SetFMUState");
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    (void)FMUState;
    return unsupported(instance, "fmi3FreeFMUState");
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)FMUState;
    (void)size;
    return unsupported(instance, "fmi3SerializedFMUStateSize");
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    (void)FMUState;
    (void)serializedState;
    (void)size;
    return unsupported(instance, "fmi3SerializeFMUState");
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    (void)serializedState;
    (void)size;
    (void)FMUState;
    return unsupported(instance, "fmi3DeserializeFMUState");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return unsupported(instance, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterConfigurationMode");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3ExitConfigurationMode");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return unsupported(instance, "fmi3EvaluateDiscreteStates");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    return unsupported(instance, "fmi3UpdateDiscreteStates");
}

/* Model exchange: not supported. */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterContinuousTimeMode");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return unsupported(instance, "fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return unsupported(instance, "fmi3SetTime");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    return unsupported(instance, "fmi3SetContinuousStates");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives;
    (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators;
    (void)nEventIndicators;
    return unsupported(instance, "fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals;
    (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    if (!instance) {
        return fmi3Error;
    }
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    if (!instance) {
        return fmi3Error;
    }
    *nContinuousStates = 0;
    return fmi3OK;
}

/* Co-simulation. */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterStepMode (the FMU has no event mode)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)valueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    return nValueReferences == 0 ? fmi3OK : unsupported(instance, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    ModelInstance *comp = COMP(instance);
    Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!comp) {
        return fmi3Error;
    }
    if (eventHandlingNeeded) {
        *eventHandlingNeeded = fmi3False;
    }
    if (terminateSimulation) {
        *terminateSimulation = fmi3False;
    }
    if (earlyReturn) {
        *earlyReturn = fmi3False;
    }
    if (comp->state != StepMode) {
        logMessage(comp, Error, "logStatusError",
                   "fmi3DoStep is only allowed after initialization (and not after an error).");
        return fmi3Error;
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
    if (lastSuccessfulTime) {
        *lastSuccessfulTime = comp->time;
    }
    return finish(comp, status);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition");
}
