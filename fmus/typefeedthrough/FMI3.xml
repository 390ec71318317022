<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="TypeFeedthrough" instantiationToken="{5d0c6a3e-2b71-4f5e-9d7e-0a4c1e8f2b63}"
  description="Every FMI variable type through one FMU: input, parameter, output per type (libcosim-style test FMU)"
  generationTool="dock-cosim fmus (Reference-FMUs style)" variableNamingConvention="flat">

  <CoSimulation modelIdentifier="TypeFeedthrough" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="false" canSerializeFMUState="false" providesIntermediateUpdate="false"
    hasEventMode="false"/>

  <UnitDefinitions>
    <Unit name="s">
      <BaseUnit s="1"/>
    </Unit>
  </UnitDefinitions>

  <TypeDefinitions>
    <EnumerationType name="Option">
      <Item name="One" value="1"/>
      <Item name="Two" value="2"/>
      <Item name="Three" value="3"/>
    </EnumerationType>
  </TypeDefinitions>

  <DefaultExperiment startTime="0.25" stopTime="1.25" stepSize="0.005"/>

  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time" unit="s"/>
    <Float64 name="Float64_continuous_input" valueReference="1" causality="input" variability="continuous" description="Continuous Float64 input (interpolated by FMPy)" start="0"/>
    <Float64 name="Float64_discrete_input" valueReference="2" causality="input" variability="discrete" description="Discrete Float64 input (held by FMPy)" start="0"/>
    <Float64 name="Float64_parameter" valueReference="3" causality="parameter" variability="fixed" initial="exact" description="Float64 increment per step" start="0.5"/>
    <Float64 name="Float64_continuous_output" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Float64_continuous_input + Float64_parameter * steps"/>
    <Float64 name="Float64_discrete_output" valueReference="5" causality="output" variability="discrete" initial="calculated" description="Float64_discrete_input + Float64_parameter * steps"/>
    <Float64 name="Float64_integral" valueReference="6" causality="output" variability="continuous" initial="calculated" description="Integral of Float64_continuous_input over time"/>
    <Float64 name="fail_time" valueReference="7" causality="parameter" variability="fixed" initial="exact" description="A step starting at or after this time returns Error (negative: never)" unit="s" start="-1"/>
    <Float64 name="Float64_array_input" valueReference="8" causality="input" variability="continuous" description="Float64 array input" start="0 0 0">
      <Dimension start="3"/>
    </Float64>
    <Float64 name="Float64_array_output" valueReference="11" causality="output" variability="continuous" initial="calculated" description="Float64_array_input[i] + Float64_parameter * steps * (i + 1)">
      <Dimension start="3"/>
    </Float64>
    <Float32 name="Float32_continuous_input" valueReference="1000" causality="input" variability="continuous" description="Continuous Float32 input" start="0"/>
    <Float32 name="Float32_parameter" valueReference="1001" causality="parameter" variability="fixed" initial="exact" description="Float32 increment per step" start="0.25"/>
    <Float32 name="Float32_continuous_output" valueReference="1002" causality="output" variability="continuous" initial="calculated" description="Float32_continuous_input + Float32_parameter * steps"/>
    <Float32 name="Float32_sized_output" valueReference="1003" causality="output" variability="continuous" initial="calculated" description="Float32_continuous_input + i + 0.5 steps; sized by n_sized">
      <Dimension valueReference="8003"/>
    </Float32>
    <Int8 name="Int8_input" valueReference="2000" causality="input" variability="discrete" description="Int8 input" start="0"/>
    <Int8 name="Int8_parameter" valueReference="2001" causality="parameter" variability="fixed" initial="exact" description="Int8 increment per step" start="3"/>
    <Int8 name="Int8_output" valueReference="2002" causality="output" variability="discrete" initial="calculated" description="Int8_input + Int8_parameter * steps (wraps around)"/>
    <UInt8 name="UInt8_input" valueReference="3000" causality="input" variability="discrete" description="UInt8 input" start="0"/>
    <UInt8 name="UInt8_parameter" valueReference="3001" causality="parameter" variability="fixed" initial="exact" description="UInt8 increment per step" start="3"/>
    <UInt8 name="UInt8_output" valueReference="3002" causality="output" variability="discrete" initial="calculated" description="UInt8_input + UInt8_parameter * steps (wraps around)"/>
    <Int16 name="Int16_input" valueReference="4000" causality="input" variability="discrete" description="Int16 input" start="0"/>
    <Int16 name="Int16_parameter" valueReference="4001" causality="parameter" variability="fixed" initial="exact" description="Int16 increment per step" start="3"/>
    <Int16 name="Int16_output" valueReference="4002" causality="output" variability="discrete" initial="calculated" description="Int16_input + Int16_parameter * steps (wraps around)"/>
    <UInt16 name="UInt16_input" valueReference="5000" causality="input" variability="discrete" description="UInt16 input" start="0"/>
    <UInt16 name="UInt16_parameter" valueReference="5001" causality="parameter" variability="fixed" initial="exact" description="UInt16 increment per step" start="3"/>
    <UInt16 name="UInt16_output" valueReference="5002" causality="output" variability="discrete" initial="calculated" description="UInt16_input + UInt16_parameter * steps (wraps around)"/>
    <Int32 name="Int32_input" valueReference="100" causality="input" variability="discrete" description="Int32 input" start="0"/>
    <Int32 name="Int32_parameter" valueReference="101" causality="parameter" variability="fixed" initial="exact" description="Int32 increment per step" start="2"/>
    <Int32 name="Int32_output" valueReference="102" causality="output" variability="discrete" initial="calculated" description="Int32_input + Int32_parameter * steps (wraps around)"/>
    <Int32 name="steps" valueReference="103" causality="output" variability="discrete" initial="calculated" description="Steps completed since initialization"/>
    <Int32 name="Int32_matrix_input" valueReference="104" causality="input" variability="discrete" description="Int32 2x3 matrix input" start="0 0 0 0 0 0">
      <Dimension start="2"/>
      <Dimension start="3"/>
    </Int32>
    <Int32 name="Int32_matrix_output" valueReference="110" causality="output" variability="discrete" initial="calculated" description="Int32_matrix_input + Int32_parameter * steps">
      <Dimension start="2"/>
      <Dimension start="3"/>
    </Int32>
    <UInt32 name="UInt32_input" valueReference="6000" causality="input" variability="discrete" description="UInt32 input" start="0"/>
    <UInt32 name="UInt32_parameter" valueReference="6001" causality="parameter" variability="fixed" initial="exact" description="UInt32 increment per step" start="3"/>
    <UInt32 name="UInt32_output" valueReference="6002" causality="output" variability="discrete" initial="calculated" description="UInt32_input + UInt32_parameter * steps (wraps around)"/>
    <Int64 name="Int64_input" valueReference="7000" causality="input" variability="discrete" description="Int64 input" start="0"/>
    <Int64 name="Int64_parameter" valueReference="7001" causality="parameter" variability="fixed" initial="exact" description="Int64 increment per step" start="3"/>
    <Int64 name="Int64_output" valueReference="7002" causality="output" variability="discrete" initial="calculated" description="Int64_input + Int64_parameter * steps (wraps around)"/>
    <UInt64 name="UInt64_input" valueReference="8000" causality="input" variability="discrete" description="UInt64 input" start="0"/>
    <UInt64 name="UInt64_parameter" valueReference="8001" causality="parameter" variability="fixed" initial="exact" description="UInt64 increment per step" start="3"/>
    <UInt64 name="UInt64_output" valueReference="8002" causality="output" variability="discrete" initial="calculated" description="UInt64_input + UInt64_parameter * steps (wraps around)"/>
    <UInt64 name="n_sized" valueReference="8003" causality="structuralParameter" variability="fixed" initial="exact" description="Length of Float32_sized_output (fixed: no configuration mode)" start="3"/>
    <Boolean name="Boolean_input" valueReference="9000" causality="input" variability="discrete" description="Boolean input" start="false"/>
    <Boolean name="Boolean_parameter" valueReference="9001" causality="parameter" variability="fixed" initial="exact" description="Toggles Boolean_output at odd steps" start="true"/>
    <Boolean name="Boolean_output" valueReference="9002" causality="output" variability="discrete" initial="calculated" description="Boolean_input XOR (Boolean_parameter AND steps odd)"/>
    <String name="String_input" valueReference="10000" causality="input" variability="discrete" description="String input">
      <Start value=""/>
    </String>
    <String name="String_parameter" valueReference="10001" causality="parameter" variability="fixed" initial="exact" description="String prefix">
      <Start value="label:"/>
    </String>
    <String name="String_output" valueReference="10002" causality="output" variability="discrete" initial="calculated" description="String_parameter + String_input + '#' + steps"/>
    <Binary name="Binary_input" valueReference="11000" causality="input" variability="discrete" description="Binary input">
      <Start value=""/>
    </Binary>
    <Binary name="Binary_parameter" valueReference="11001" causality="parameter" variability="fixed" initial="exact" description="Binary prefix">
      <Start value="cafe"/>
    </Binary>
    <Binary name="Binary_output" valueReference="11002" causality="output" variability="discrete" initial="calculated" description="Binary_parameter + Binary_input + one byte (steps mod 256)"/>
    <Enumeration name="Enumeration_input" valueReference="12000" causality="input" variability="discrete" description="Enumeration input (an item of Option)" declaredType="Option" start="1"/>
    <Enumeration name="Enumeration_parameter" valueReference="12001" causality="parameter" variability="fixed" initial="exact" description="Enumeration offset (an item of Option)" declaredType="Option" start="2"/>
    <Enumeration name="Enumeration_output" valueReference="12002" causality="output" variability="discrete" initial="calculated" description="Item (input - 1 + parameter - 1 + steps) mod 3 + 1 of Option" declaredType="Option"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="4"/>
    <Output valueReference="5"/>
    <Output valueReference="6"/>
    <Output valueReference="11"/>
    <Output valueReference="1002"/>
    <Output valueReference="1003"/>
    <Output valueReference="2002"/>
    <Output valueReference="3002"/>
    <Output valueReference="4002"/>
    <Output valueReference="5002"/>
    <Output valueReference="102"/>
    <Output valueReference="103"/>
    <Output valueReference="110"/>
    <Output valueReference="6002"/>
    <Output valueReference="7002"/>
    <Output valueReference="8002"/>
    <Output valueReference="9002"/>
    <Output valueReference="10002"/>
    <Output valueReference="11002"/>
    <Output valueReference="12002"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="5"/>
    <InitialUnknown valueReference="6"/>
    <InitialUnknown valueReference="11"/>
    <InitialUnknown valueReference="1002"/>
    <InitialUnknown valueReference="1003"/>
    <InitialUnknown valueReference="2002"/>
    <InitialUnknown valueReference="3002"/>
    <InitialUnknown valueReference="4002"/>
    <InitialUnknown valueReference="5002"/>
    <InitialUnknown valueReference="102"/>
    <InitialUnknown valueReference="103"/>
    <InitialUnknown valueReference="110"/>
    <InitialUnknown valueReference="6002"/>
    <InitialUnknown valueReference="7002"/>
    <InitialUnknown valueReference="8002"/>
    <InitialUnknown valueReference="9002"/>
    <InitialUnknown valueReference="10002"/>
    <InitialUnknown valueReference="11002"/>
    <InitialUnknown valueReference="12002"/>
  </ModelStructure>

</fmiModelDescription>
