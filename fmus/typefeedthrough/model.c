/*
 * model.c -- TypeFeedthrough: every FMI variable type through one FMU.
 *
 * For every type T there is an input T_input, a parameter T_parameter and an
 * output T_output. After the k-th step (k = the output `steps`; 0 at
 * initialization) the outputs are:
 *
 *   numeric T:     T_output    = T_input + T_parameter * k   (integers wrap around in T)
 *   arrays:        Float64_array_output[i] = Float64_array_input[i] + Float64_parameter * k * (i + 1)
 *                  Int32_matrix_output[i][j] = Int32_matrix_input[i][j] + Int32_parameter * k
 *                  Float32_sized_output[i] = Float32_continuous_input + i + 0.5 k  (size: n_sized = 3)
 *   Boolean:       Boolean_output = Boolean_input XOR (Boolean_parameter AND k odd)
 *   String:        String_output  = String_parameter + String_input + "#" + k
 *   Binary:        Binary_output  = Binary_parameter + Binary_input + one byte (k mod 256)
 *   Enumeration:   Enumeration_output = the item (input - 1 + parameter - 1 + k) mod 3 + 1 of Option
 *   Float64_integral integrates Float64_continuous_input (held over the step).
 *
 * So the outputs change at every step even with constant inputs, and every
 * value depends on the inputs and parameters of its own type.
 *
 * Deliberate errors, each with a logged message: an Enumeration input or
 * parameter that is not an item of Option (1, 2, 3); a step that starts at or
 * after the parameter fail_time (if fail_time >= 0), to test how a master
 * keeps what it recorded when an FMU fails mid-run.
 */

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "model.h"

#define STRING_BUFFER_SIZE 512
#define ENUMERATION_ITEMS 3

#define F64 TypeFloat64
#define F32 TypeFloat32
#define INPUT KindInput
#define OUTPUT KindOutput
#define PARAMETER KindParameter

const ModelVariable modelVariables[] = {
    {"time", F64, KindIndependent, vr_time, 1},
    {"Float64_continuous_input", F64, INPUT, vr_Float64_continuous_input, 1},
    {"Float64_discrete_input", F64, INPUT, vr_Float64_discrete_input, 1},
    {"Float64_parameter", F64, PARAMETER, vr_Float64_parameter, 1},
    {"Float64_continuous_output", F64, OUTPUT, vr_Float64_continuous_output, 1},
    {"Float64_discrete_output", F64, OUTPUT, vr_Float64_discrete_output, 1},
    {"Float64_integral", F64, OUTPUT, vr_Float64_integral, 1},
    {"fail_time", F64, PARAMETER, vr_fail_time, 1},
    {"Float64_array_input", F64, INPUT, vr_Float64_array_input, ARRAY_LENGTH},
    {"Float64_array_output", F64, OUTPUT, vr_Float64_array_output, ARRAY_LENGTH},
    {"Float32_continuous_input", F32, INPUT, vr_Float32_continuous_input, 1},
    {"Float32_parameter", F32, PARAMETER, vr_Float32_parameter, 1},
    {"Float32_continuous_output", F32, OUTPUT, vr_Float32_continuous_output, 1},
    {"Float32_sized_output", F32, OUTPUT, vr_Float32_sized_output, SIZED_LENGTH},
    {"Int8_input", TypeInt8, INPUT, INT8_VR_BASE + INTEGER_INPUT, 1},
    {"Int8_parameter", TypeInt8, PARAMETER, INT8_VR_BASE + INTEGER_PARAMETER, 1},
    {"Int8_output", TypeInt8, OUTPUT, INT8_VR_BASE + INTEGER_OUTPUT, 1},
    {"UInt8_input", TypeUInt8, INPUT, UINT8_VR_BASE + INTEGER_INPUT, 1},
    {"UInt8_parameter", TypeUInt8, PARAMETER, UINT8_VR_BASE + INTEGER_PARAMETER, 1},
    {"UInt8_output", TypeUInt8, OUTPUT, UINT8_VR_BASE + INTEGER_OUTPUT, 1},
    {"Int16_input", TypeInt16, INPUT, INT16_VR_BASE + INTEGER_INPUT, 1},
    {"Int16_parameter", TypeInt16, PARAMETER, INT16_VR_BASE + INTEGER_PARAMETER, 1},
    {"Int16_output", TypeInt16, OUTPUT, INT16_VR_BASE + INTEGER_OUTPUT, 1},
    {"UInt16_input", TypeUInt16, INPUT, UINT16_VR_BASE + INTEGER_INPUT, 1},
    {"UInt16_parameter", TypeUInt16, PARAMETER, UINT16_VR_BASE + INTEGER_PARAMETER, 1},
    {"UInt16_output", TypeUInt16, OUTPUT, UINT16_VR_BASE + INTEGER_OUTPUT, 1},
    {"Int32_input", TypeInt32, INPUT, vr_Int32_input, 1},
    {"Int32_parameter", TypeInt32, PARAMETER, vr_Int32_parameter, 1},
    {"Int32_output", TypeInt32, OUTPUT, vr_Int32_output, 1},
    {"steps", TypeInt32, OUTPUT, vr_steps, 1},
    {"Int32_matrix_input", TypeInt32, INPUT, vr_Int32_matrix_input, MATRIX_ROWS * MATRIX_COLUMNS},
    {"Int32_matrix_output", TypeInt32, OUTPUT, vr_Int32_matrix_output, MATRIX_ROWS * MATRIX_COLUMNS},
    {"UInt32_input", TypeUInt32, INPUT, UINT32_VR_BASE + INTEGER_INPUT, 1},
    {"UInt32_parameter", TypeUInt32, PARAMETER, UINT32_VR_BASE + INTEGER_PARAMETER, 1},
    {"UInt32_output", TypeUInt32, OUTPUT, UINT32_VR_BASE + INTEGER_OUTPUT, 1},
    {"Int64_input", TypeInt64, INPUT, INT64_VR_BASE + INTEGER_INPUT, 1},
    {"Int64_parameter", TypeInt64, PARAMETER, INT64_VR_BASE + INTEGER_PARAMETER, 1},
    {"Int64_output", TypeInt64, OUTPUT, INT64_VR_BASE + INTEGER_OUTPUT, 1},
    {"UInt64_input", TypeUInt64, INPUT, UINT64_VR_BASE + INTEGER_INPUT, 1},
    {"UInt64_parameter", TypeUInt64, PARAMETER, UINT64_VR_BASE + INTEGER_PARAMETER, 1},
    {"UInt64_output", TypeUInt64, OUTPUT, UINT64_VR_BASE + INTEGER_OUTPUT, 1},
    {"n_sized", TypeUInt64, KindStructuralParameter, vr_UInt64_n_sized, 1},
    {"Boolean_input", TypeBoolean, INPUT, vr_Boolean_input, 1},
    {"Boolean_parameter", TypeBoolean, PARAMETER, vr_Boolean_parameter, 1},
    {"Boolean_output", TypeBoolean, OUTPUT, vr_Boolean_output, 1},
    {"String_input", TypeString, INPUT, vr_String_input, 1},
    {"String_parameter", TypeString, PARAMETER, vr_String_parameter, 1},
    {"String_output", TypeString, OUTPUT, vr_String_output, 1},
    {"Binary_input", TypeBinary, INPUT, vr_Binary_input, 1},
    {"Binary_parameter", TypeBinary, PARAMETER, vr_Binary_parameter, 1},
    {"Binary_output", TypeBinary, OUTPUT, vr_Binary_output, 1},
    {"Enumeration_input", TypeEnumeration, INPUT, vr_Enumeration_input, 1},
    {"Enumeration_parameter", TypeEnumeration, PARAMETER, vr_Enumeration_parameter, 1},
    {"Enumeration_output", TypeEnumeration, OUTPUT, vr_Enumeration_output, 1},
};
const size_t nModelVariables = sizeof(modelVariables) / sizeof(modelVariables[0]);

#define STORED(TYPE, VR) ((VR) - TYPE##_VR_BASE)

void setStartValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    static const uint8_t binary_parameter[] = {0xca, 0xfe};
    /* calloc'ed instance or reset: numbers start at 0, owned values were freed. */
    memset(d->float64, 0, sizeof(d->float64));
    memset(d->float32, 0, sizeof(d->float32));
    memset(d->int8, 0, sizeof(d->int8));
    memset(d->uint8, 0, sizeof(d->uint8));
    memset(d->int16, 0, sizeof(d->int16));
    memset(d->uint16, 0, sizeof(d->uint16));
    memset(d->int32, 0, sizeof(d->int32));
    memset(d->uint32, 0, sizeof(d->uint32));
    memset(d->int64, 0, sizeof(d->int64));
    memset(d->uint64, 0, sizeof(d->uint64));
    memset(d->boolean, 0, sizeof(d->boolean));
    d->float64[vr_Float64_parameter] = 0.5;
    d->float64[vr_fail_time] = -1.0;
    d->float32[STORED(FLOAT32, vr_Float32_parameter)] = 0.25f;
    d->int8[INTEGER_PARAMETER] = 3;
    d->uint8[INTEGER_PARAMETER] = 3;
    d->int16[INTEGER_PARAMETER] = 3;
    d->uint16[INTEGER_PARAMETER] = 3;
    d->int32[STORED(INT32, vr_Int32_parameter)] = 2;
    d->uint32[INTEGER_PARAMETER] = 3;
    d->int64[INTEGER_PARAMETER] = 3;
    d->uint64[INTEGER_PARAMETER] = 3;
    d->uint64[STORED(UINT64, vr_UInt64_n_sized)] = SIZED_LENGTH;
    d->boolean[STORED(BOOLEAN, vr_Boolean_parameter)] = true;
    d->enumeration[STORED(ENUMERATION, vr_Enumeration_input)] = 1;
    d->enumeration[STORED(ENUMERATION, vr_Enumeration_parameter)] = 2;
    d->enumeration[STORED(ENUMERATION, vr_Enumeration_output)] = 1;
    /* Out of memory here leaves a NULL that the getters return; there is no status to report it with. */
    assignString(comp, STORED(STRING, vr_String_input), "");
    assignString(comp, STORED(STRING, vr_String_parameter), "label:");
    assignString(comp, STORED(STRING, vr_String_output), "");
    assignBinary(comp, STORED(BINARY, vr_Binary_input), NULL, 0);
    assignBinary(comp, STORED(BINARY, vr_Binary_parameter), binary_parameter, sizeof(binary_parameter));
    assignBinary(comp, STORED(BINARY, vr_Binary_output), NULL, 0);
}

static Status checkItem(ModelInstance *comp, uint32_t vr) {
    const int64_t value = comp->data.enumeration[STORED(ENUMERATION, vr)];
    if (value < 1 || value > ENUMERATION_ITEMS) {
        logMessage(comp, Error, "logStatusError", "%s must be an item of Option (1, 2 or 3), got %lld at t = %.9g s.",
                   variableName(TypeEnumeration, vr), (long long)value, comp->time);
        return Error;
    }
    return OK;
}

/* out = in + parameter * k in the integer type, wrapping around (computed in uint64_t). */
#define WRAPPED_SUM(TYPE, ARRAY, k)                                                                           \
    d->ARRAY[INTEGER_OUTPUT] = (TYPE)((uint64_t)d->ARRAY[INTEGER_INPUT] +                                     \
                                      (uint64_t)d->ARRAY[INTEGER_PARAMETER] * (uint64_t)(k))

static void numericOutputs(ModelData *d, int32_t k) {
    size_t i;
    double *f = d->float64;
    float *g = d->float32;
    int32_t *n = d->int32;
    f[vr_Float64_continuous_output] = f[vr_Float64_continuous_input] + f[vr_Float64_parameter] * k;
    f[vr_Float64_discrete_output] = f[vr_Float64_discrete_input] + f[vr_Float64_parameter] * k;
    for (i = 0; i < ARRAY_LENGTH; i++) {
        f[vr_Float64_array_output + i] = f[vr_Float64_array_input + i] + f[vr_Float64_parameter] * k * (double)(i + 1);
    }
    g[STORED(FLOAT32, vr_Float32_continuous_output)] =
        g[STORED(FLOAT32, vr_Float32_continuous_input)] + g[STORED(FLOAT32, vr_Float32_parameter)] * (float)k;
    for (i = 0; i < SIZED_LENGTH; i++) {
        g[STORED(FLOAT32, vr_Float32_sized_output) + i] =
            g[STORED(FLOAT32, vr_Float32_continuous_input)] + (float)i + 0.5f * (float)k;
    }
    WRAPPED_SUM(int8_t, int8, k);
    WRAPPED_SUM(uint8_t, uint8, k);
    WRAPPED_SUM(int16_t, int16, k);
    WRAPPED_SUM(uint16_t, uint16, k);
    WRAPPED_SUM(uint32_t, uint32, k);
    WRAPPED_SUM(int64_t, int64, k);
    WRAPPED_SUM(uint64_t, uint64, k);
    n[STORED(INT32, vr_Int32_output)] = (int32_t)((uint32_t)n[STORED(INT32, vr_Int32_input)] +
                                                  (uint32_t)n[STORED(INT32, vr_Int32_parameter)] * (uint32_t)k);
    for (i = 0; i < MATRIX_ROWS * MATRIX_COLUMNS; i++) {
        n[STORED(INT32, vr_Int32_matrix_output) + i] = (int32_t)((uint32_t)n[STORED(INT32, vr_Int32_matrix_input) + i] +
                                                                 (uint32_t)n[STORED(INT32, vr_Int32_parameter)] * (uint32_t)k);
    }
    d->boolean[STORED(BOOLEAN, vr_Boolean_output)] =
        d->boolean[STORED(BOOLEAN, vr_Boolean_input)] != (d->boolean[STORED(BOOLEAN, vr_Boolean_parameter)] && k % 2 == 1);
}

static Status textOutputs(ModelInstance *comp, int32_t k) {
    ModelData *d = &comp->data;
    char text[STRING_BUFFER_SIZE];
    uint8_t bytes[STRING_BUFFER_SIZE];
    const size_t parameterSize = d->binarySize[STORED(BINARY, vr_Binary_parameter)];
    const size_t inputSize = d->binarySize[STORED(BINARY, vr_Binary_input)];
    snprintf(text, sizeof(text), "%s%s#%d", d->string[STORED(STRING, vr_String_parameter)],
             d->string[STORED(STRING, vr_String_input)], (int)k);
    if (assignString(comp, STORED(STRING, vr_String_output), text) >= Error) {
        return Error;
    }
    if (parameterSize + inputSize + 1 > sizeof(bytes)) {
        logMessage(comp, Error, "logStatusError", "Binary_parameter and Binary_input are longer than %zu bytes.",
                   sizeof(bytes) - 1);
        return Error;
    }
    if (parameterSize > 0) {
        memcpy(bytes, d->binary[STORED(BINARY, vr_Binary_parameter)], parameterSize);
    }
    if (inputSize > 0) {
        memcpy(bytes + parameterSize, d->binary[STORED(BINARY, vr_Binary_input)], inputSize);
    }
    bytes[parameterSize + inputSize] = (uint8_t)(k & 0xff);
    return assignBinary(comp, STORED(BINARY, vr_Binary_output), bytes, parameterSize + inputSize + 1);
}

static Status calculateOutputs(ModelInstance *comp) {
    ModelData *d = &comp->data;
    const int32_t k = d->int32[STORED(INT32, vr_steps)];
    if (checkItem(comp, vr_Enumeration_input) >= Error || checkItem(comp, vr_Enumeration_parameter) >= Error) {
        return Error;
    }
    numericOutputs(d, k);
    d->enumeration[STORED(ENUMERATION, vr_Enumeration_output)] =
        (d->enumeration[STORED(ENUMERATION, vr_Enumeration_input)] - 1 +
         d->enumeration[STORED(ENUMERATION, vr_Enumeration_parameter)] - 1 + k) % ENUMERATION_ITEMS + 1;
    return textOutputs(comp, k);
}

Status initialize(ModelInstance *comp) {
    comp->data.int32[STORED(INT32, vr_steps)] = 0;
    comp->data.float64[vr_Float64_integral] = 0.0;
    return calculateOutputs(comp);
}

Status doStep(ModelInstance *comp, double h) {
    double *f = comp->data.float64;
    if (f[vr_fail_time] >= 0.0 && comp->time >= f[vr_fail_time]) {
        logMessage(comp, Error, "logStatusError", "fail_time reached: the step from t = %.9g s is refused (fail_time = %g s).",
                   comp->time, f[vr_fail_time]);
        return Error;
    }
    f[vr_Float64_integral] += h * f[vr_Float64_continuous_input];
    comp->data.int32[STORED(INT32, vr_steps)] += 1;
    return calculateOutputs(comp);
}
