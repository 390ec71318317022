/*
 * config.h -- TypeFeedthrough: one input, one parameter and one output of every
 * FMI variable type, plus arrays (FMI 3.0), to test the master and `cosim fmu`
 * the way libcosim tests its own with per-type identity FMUs.
 *
 * Value references follow model.h: a variable of type T has value reference
 * T_VR_BASE + the index of its first element in T's storage. They must match
 * FMI2.xml and FMI3.xml (FMI 2.0 declares the Real, Integer, Boolean, String
 * and Enumeration subset).
 */

#ifndef config_h
#define config_h

#define MODEL_IDENTIFIER TypeFeedthrough
#define INSTANTIATION_TOKEN "{5d0c6a3e-2b71-4f5e-9d7e-0a4c1e8f2b63}"

#define ARRAY_LENGTH 3 /* Float64_array_*: <Dimension start="3"/> */
#define MATRIX_ROWS 2  /* Int32_matrix_*: <Dimension start="2"/><Dimension start="3"/> */
#define MATRIX_COLUMNS 3
#define SIZED_LENGTH 3 /* Float32_sized_output: its dimension is the structural parameter n_sized */

enum {
    vr_time = 0,
    vr_Float64_continuous_input = 1,
    vr_Float64_discrete_input = 2,
    vr_Float64_parameter = 3,
    vr_Float64_continuous_output = 4,
    vr_Float64_discrete_output = 5,
    vr_Float64_integral = 6,
    vr_fail_time = 7,
    vr_Float64_array_input = 8,   /* .. 10 */
    vr_Float64_array_output = 11, /* .. 13 */

    vr_Int32_input = INT32_VR_BASE + 0,
    vr_Int32_parameter = INT32_VR_BASE + 1,
    vr_Int32_output = INT32_VR_BASE + 2,
    vr_steps = INT32_VR_BASE + 3,
    vr_Int32_matrix_input = INT32_VR_BASE + 4,   /* .. + 9 */
    vr_Int32_matrix_output = INT32_VR_BASE + 10, /* .. + 15 */

    vr_Float32_continuous_input = FLOAT32_VR_BASE + 0,
    vr_Float32_parameter = FLOAT32_VR_BASE + 1,
    vr_Float32_continuous_output = FLOAT32_VR_BASE + 2,
    vr_Float32_sized_output = FLOAT32_VR_BASE + 3, /* .. + 5 */

    vr_UInt64_n_sized = UINT64_VR_BASE + 3,

    vr_Boolean_input = BOOLEAN_VR_BASE + 0,
    vr_Boolean_parameter = BOOLEAN_VR_BASE + 1,
    vr_Boolean_output = BOOLEAN_VR_BASE + 2,

    vr_String_input = STRING_VR_BASE + 0,
    vr_String_parameter = STRING_VR_BASE + 1,
    vr_String_output = STRING_VR_BASE + 2,

    vr_Binary_input = BINARY_VR_BASE + 0,
    vr_Binary_parameter = BINARY_VR_BASE + 1,
    vr_Binary_output = BINARY_VR_BASE + 2,

    vr_Enumeration_input = ENUMERATION_VR_BASE + 0,
    vr_Enumeration_parameter = ENUMERATION_VR_BASE + 1,
    vr_Enumeration_output = ENUMERATION_VR_BASE + 2
};

/* Integer types other than Int32: input, parameter, output at base + 0, 1, 2. */
#define INTEGER_INPUT 0
#define INTEGER_PARAMETER 1
#define INTEGER_OUTPUT 2

/* Elements of each type's storage (model.h). */
#define N_FLOAT64 14
#define N_FLOAT32 6
#define N_INT8 3
#define N_UINT8 3
#define N_INT16 3
#define N_UINT16 3
#define N_INT32 16
#define N_UINT32 3
#define N_INT64 3
#define N_UINT64 4
#define N_BOOLEAN 3
#define N_STRING 3
#define N_BINARY 3
#define N_ENUMERATION 3

#define N_INTERNAL_STATES 1

#endif /* config_h */
