/*
 * model.h -- the interface between one model (model.c + config.h) and the
 * FMI 2.0 / FMI 3.0 co-simulation wrappers (fmi2Functions.c, fmi3Functions.c).
 *
 * Written in the style of the Modelica Reference-FMUs
 * (https://github.com/modelica/Reference-FMUs, BSD-2-Clause): a model only
 * lists its variables, fills in its start values, its initialization and its
 * doStep; the wrappers do the FMI bookkeeping (instantiation, modes, logging,
 * typed get/set with their checks).
 *
 * Variables: a model lists every variable once in modelVariables[] (name,
 * type, kind, value reference, number of elements). The values of each type
 * live in one array of ModelData (float64[], float32[], ..., string[],
 * binary[]); a variable of type T with value reference vr occupies the
 * elements [vr - T_VR_BASE, vr - T_VR_BASE + count) of T's array. So value
 * references are unique across types (FMI 3.0 needs that) and an array
 * variable (FMI 3.0 <Dimension>) simply spans `count` consecutive elements.
 * Value reference 0 is the independent variable "time" (read from comp->time).
 *
 * config.h sets how many elements each type's array holds: N_FLOAT64,
 * N_INT32, ... (a type left undefined has none).
 */

#ifndef model_h
#define model_h

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* Value-reference bases, one per type. */
#define FLOAT64_VR_BASE 0
#define INT32_VR_BASE 100
#define FLOAT32_VR_BASE 1000
#define INT8_VR_BASE 2000
#define UINT8_VR_BASE 3000
#define INT16_VR_BASE 4000
#define UINT16_VR_BASE 5000
#define UINT32_VR_BASE 6000
#define INT64_VR_BASE 7000
#define UINT64_VR_BASE 8000
#define BOOLEAN_VR_BASE 9000
#define STRING_VR_BASE 10000
#define BINARY_VR_BASE 11000
#define ENUMERATION_VR_BASE 12000

#include "config.h"

#ifndef N_FLOAT64
#define N_FLOAT64 0
#endif
#ifndef N_FLOAT32
#define N_FLOAT32 0
#endif
#ifndef N_INT8
#define N_INT8 0
#endif
#ifndef N_UINT8
#define N_UINT8 0
#endif
#ifndef N_INT16
#define N_INT16 0
#endif
#ifndef N_UINT16
#define N_UINT16 0
#endif
#ifndef N_INT32
#define N_INT32 0
#endif
#ifndef N_UINT32
#define N_UINT32 0
#endif
#ifndef N_INT64
#define N_INT64 0
#endif
#ifndef N_UINT64
#define N_UINT64 0
#endif
#ifndef N_BOOLEAN
#define N_BOOLEAN 0
#endif
#ifndef N_STRING
#define N_STRING 0
#endif
#ifndef N_BINARY
#define N_BINARY 0
#endif
#ifndef N_ENUMERATION
#define N_ENUMERATION 0
#endif
#ifndef N_INTERNAL_STATES
#define N_INTERNAL_STATES 1
#endif

/* C arrays cannot be empty: a type without variables still gets one element. */
#define ALLOCATED(n) ((n) > 0 ? (n) : 1)

typedef enum { OK, Warning, Discard, Error, Fatal } Status;

typedef enum {
    Instantiated,
    InitializationMode,
    StepMode,
    Terminated,
    Failed
} ModelState;

/* The FMI 3.0 types (FMI 2.0 Real = Float64, Integer = Int32; Enumeration is
   read with fmi2GetInteger / fmi3GetInt64). */
typedef enum {
    TypeFloat64,
    TypeFloat32,
    TypeInt8,
    TypeUInt8,
    TypeInt16,
    TypeUInt16,
    TypeInt32,
    TypeUInt32,
    TypeInt64,
    TypeUInt64,
    TypeBoolean,
    TypeString,
    TypeBinary,
    TypeEnumeration
} VariableType;

/* What a variable is, so the wrappers can refuse illegal set calls. */
typedef enum {
    KindIndependent,
    KindOutput,
    KindInput,
    KindParameter,            /* fixed: settable until initialization ends */
    KindStructuralParameter   /* sizes an array: this FMU has no configuration mode, never settable */
} VariableKind;

typedef struct {
    const char *name;
    VariableType type;
    VariableKind kind;
    uint32_t valueReference;
    size_t count; /* number of elements: 1 for a scalar */
} ModelVariable;

typedef struct {
    double float64[ALLOCATED(N_FLOAT64)];
    float float32[ALLOCATED(N_FLOAT32)];
    int8_t int8[ALLOCATED(N_INT8)];
    uint8_t uint8[ALLOCATED(N_UINT8)];
    int16_t int16[ALLOCATED(N_INT16)];
    uint16_t uint16[ALLOCATED(N_UINT16)];
    int32_t int32[ALLOCATED(N_INT32)];
    uint32_t uint32[ALLOCATED(N_UINT32)];
    int64_t int64[ALLOCATED(N_INT64)];
    uint64_t uint64[ALLOCATED(N_UINT64)];
    bool boolean[ALLOCATED(N_BOOLEAN)];
    char *string[ALLOCATED(N_STRING)];       /* owned, NUL-terminated (never NULL after start values) */
    uint8_t *binary[ALLOCATED(N_BINARY)];    /* owned */
    size_t binarySize[ALLOCATED(N_BINARY)];
    int64_t enumeration[ALLOCATED(N_ENUMERATION)];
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
extern const ModelVariable modelVariables[];
extern const size_t nModelVariables;

void setStartValues(ModelInstance *comp);
/* Checks the parameters and computes the initial outputs (exitInitializationMode). */
Status initialize(ModelInstance *comp);
/* Advances the model from comp->time by h with the inputs held. */
Status doStep(ModelInstance *comp, double h);

/* Shared helpers (cosimulation.c). */
void logMessage(ModelInstance *comp, Status status, const char *category, const char *format, ...);
const char *variableName(VariableType type, uint32_t valueReference);
/* The variable of value reference vr whose type is `type` or `alias` (e.g. Int32 or Enumeration); NULL, logged, if none. */
const ModelVariable *findVariable(ModelInstance *comp, uint32_t vr, VariableType type, VariableType alias,
                                  const char *function);
/* Where the first element of a variable lives, and the size of one element. */
void *variableStorage(ModelInstance *comp, const ModelVariable *variable, size_t *elementSize);
/* Whether a set call may change the variable now (logs why not). */
bool canSet(ModelInstance *comp, const ModelVariable *variable);
/* Copy a variable's elements to / from values[*index ...] (same element type as its storage), advance *index.
   The set checks canSet; Strings are copied into owned memory. Binary has its own handling in fmi3Functions.c. */
Status getElements(ModelInstance *comp, const ModelVariable *variable, void *values, size_t nValues, size_t *index,
                   const char *function);
Status setElements(ModelInstance *comp, const ModelVariable *variable, const void *values, size_t nValues,
                   size_t *index, const char *function);
/* Replace an owned String / Binary element (start values, set calls); Error if out of memory. */
Status assignString(ModelInstance *comp, size_t index, const char *value);
Status assignBinary(ModelInstance *comp, size_t index, const uint8_t *value, size_t size);
ModelInstance *createInstance(const char *instanceName, void *environment, GenericFunction fmiLogger,
                              MessageSink sink, bool loggingOn);

/* x_dot = f(comp, x): the state derivative of a model (its inputs and parameters read from comp). */
typedef void (*Derivatives)(const ModelInstance *comp, const double *x, double *xdot);
#define MAX_STATES 16
/* The doStep of a model whose n continuous states are the Float64 variables firstState .. firstState + n - 1
   and whose inputs are the Float64 variables firstInput .. lastInput: an input that is not finite is an Error
   (logged, naming it); then `substeps` classical RK4 steps of h / substeps with the inputs held; a state that
   becomes non-finite is an Error; else the states are stored. */
Status integrateStates(ModelInstance *comp, Derivatives f, uint32_t firstState, int n, uint32_t firstInput,
                       uint32_t lastInput, double h, int substeps);
/* Free the owned strings and binaries (freeInstance, reset). */
void freeOwnedValues(ModelInstance *comp);
void freeInstance(ModelInstance *comp);

#endif /* model_h */
