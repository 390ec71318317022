/*
 * model.h -- the interface between one model (model.c + config.h) and the
 * FMI 2.0 / FMI 3.0 co-simulation wrappers (fmi2Functions.c, fmi3Functions.c).
 *
 * Written in the style of the Modelica Reference-FMUs
 * (https://github.com/modelica/Reference-FMUs, BSD-2-Clause): a model only
 * fills in its start values, its initialization and its doStep; the wrappers
 * do the FMI bookkeeping (instantiation, modes, logging, get/set checks).
 *
 * Variables: every Float64 (FMI 2.0 Real) variable is stored in
 * ModelData.real[] at the index of its value reference (vr 0 is the
 * independent variable "time"); every Int32 (FMI 2.0 Integer) variable in
 * ModelData.integer[] at index (value reference - INTEGER_VR_BASE).
 */

#ifndef model_h
#define model_h

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "config.h"

#define INTEGER_VR_BASE 100

#if N_INTEGERS > 0
#define N_INTEGERS_ALLOCATED N_INTEGERS
#else
#define N_INTEGERS_ALLOCATED 1
#endif

typedef enum { OK, Warning, Discard, Error, Fatal } Status;

typedef enum {
    Instantiated,
    InitializationMode,
    StepMode,
    Terminated,
    Failed
} ModelState;

/* What a variable is, so the wrappers can refuse illegal set calls. */
typedef enum {
    KindIndependent,
    KindOutput,
    KindInput,
    KindParameter
} VariableKind;

typedef struct {
    double real[N_REALS];
    int32_t integer[N_INTEGERS_ALLOCATED];
    double internal[N_INTERNAL_STATES];
} ModelData;

struct ModelInstance;

/* Any function pointer (the FMI logger types differ between FMI versions). */
typedef void (*GenericFunction)(void);

/* Forwards one formatted message to the FMI logger of the wrapper in use. */
typedef void (*MessageSink)(struct ModelInstance *comp, Status status, const char *category, const char *message);

typedef struct ModelInstance {
    char *instanceName;
    void *environment;       /* FMI component / instance environment */
    GenericFunction fmiLogger; /* fmi2CallbackLogger or fmi3LogMessageCallback */
    MessageSink sink;
    bool loggingOn;
    ModelState state;
    double time;
    ModelData data;
} ModelInstance;

/* Defined by each model (model.c). */
extern const char *const realNames[N_REALS];
extern const VariableKind realKinds[N_REALS];
extern const char *const integerNames[N_INTEGERS_ALLOCATED];
extern const VariableKind integerKinds[N_INTEGERS_ALLOCATED];

void setStartValues(ModelInstance *comp);
/* Checks the parameters and computes the initial outputs (exitInitializationMode). */
Status initialize(ModelInstance *comp);
/* Advances the model from comp->time by h with the inputs held. */
Status doStep(ModelInstance *comp, double h);

/* Shared helpers (defined in the wrappers). */
void logMessage(ModelInstance *comp, Status status, const char *category, const char *format, ...);
Status setFloat64Value(ModelInstance *comp, uint32_t vr, double value);
Status getFloat64Value(ModelInstance *comp, uint32_t vr, double *value);
Status setInt32Value(ModelInstance *comp, uint32_t vr, int32_t value);
Status getInt32Value(ModelInstance *comp, uint32_t vr, int32_t *value);
ModelInstance *createInstance(const char *instanceName, void *environment, GenericFunction fmiLogger,
                              MessageSink sink, bool loggingOn);
void freeInstance(ModelInstance *comp);

#endif /* model_h */
