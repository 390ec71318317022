<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="TypeFeedthrough" guid="{5d0c6a3e-2b71-4f5e-9d7e-0a4c1e8f2b63}"
  description="Every FMI variable type through one FMU: input, parameter, output per type (libcosim-style test FMU)"
  generationTool="dock-cosim fmus (Reference-FMUs style)" variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="TypeFeedthrough" canHandleVariableCommunicationStepSize="true"
    canNotUseMemoryManagementFunctions="true">
    <SourceFiles>
      <File name="model.c"/>
      <File name="cosimulation.c"/>
      <File name="fmi2Functions.c"/>
    </SourceFiles>
  </CoSimulation>

  <UnitDefinitions>
    <Unit name="s">
      <BaseUnit s="1"/>
    </Unit>
  </UnitDefinitions>

  <TypeDefinitions>
    <SimpleType name="Option">
      <Enumeration>
        <Item name="One" value="1"/>
        <Item name="Two" value="2"/>
        <Item name="Three" value="3"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>

  <DefaultExperiment startTime="0.25" stopTime="1.25" stepSize="0.005"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="Float64_continuous_input" valueReference="1" causality="input" variability="continuous" description="Continuous Float64 input (interpolated by FMPy)">
      <Real start="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="Float64_discrete_input" valueReference="2" causality="input" variability="discrete" description="Discrete Float64 input (held by FMPy)">
      <Real start="0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="Float64_parameter" valueReference="3" causality="parameter" variability="fixed" initial="exact" description="Float64 increment per step">
      <Real start="0.5"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="Float64_continuous_output" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Float64_continuous_input + Float64_parameter * steps">
      <Real/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="Float64_discrete_output" valueReference="5" causality="output" variability="discrete" initial="calculated" description="Float64_discrete_input + Float64_parameter * steps">
      <Real/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="Float64_integral" valueReference="6" causality="output" variability="continuous" initial="calculated" description="Integral of Float64_continuous_input over time">
      <Real/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="fail_time" valueReference="7" causality="parameter" variability="fixed" initial="exact" description="A step starting at or after this time returns Error (negative: never)">
      <Real unit="s" start="-1"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="Int32_input" valueReference="100" causality="input" variability="discrete" description="Int32 input">
      <Integer start="0"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="Int32_parameter" valueReference="101" causality="parameter" variability="fixed" initial="exact" description="Int32 increment per step">
      <Integer start="2"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="Int32_output" valueReference="102" causality="output" variability="discrete" initial="calculated" description="Int32_input + Int32_parameter * steps (wraps around)">
      <Integer/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="steps" valueReference="103" causality="output" variability="discrete" initial="calculated" description="Steps completed since initialization">
      <Integer/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="Boolean_input" valueReference="9000" causality="input" variability="discrete" description="Boolean input">
      <Boolean start="false"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="Boolean_parameter" valueReference="9001" causality="parameter" variability="fixed" initial="exact" description="Toggles Boolean_output at odd steps">
      <Boolean start="true"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="Boolean_output" valueReference="9002" causality="output" variability="discrete" initial="calculated" description="Boolean_input XOR (Boolean_parameter AND steps odd)">
      <Boolean/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="String_input" valueReference="10000" causality="input" variability="discrete" description="String input">
      <String start=""/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="String_parameter" valueReference="10001" causality="parameter" variability="fixed" initial="exact" description="String prefix">
      <String start="label:"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="String_output" valueReference="10002" causality="output" variability="discrete" initial="calculated" description="String_parameter + String_input + '#' + steps">
      <String/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="Enumeration_input" valueReference="12000" causality="input" variability="discrete" description="Enumeration input (an item of Option)">
      <Enumeration declaredType="Option" start="1"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="Enumeration_parameter" valueReference="12001" causality="parameter" variability="fixed" initial="exact" description="Enumeration offset (an item of Option)">
      <Enumeration declaredType="Option" start="2"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="Enumeration_output" valueReference="12002" causality="output" variability="discrete" initial="calculated" description="Item (input - 1 + parameter - 1 + steps) mod 3 + 1 of Option">
      <Enumeration declaredType="Option"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="15"/>
      <Unknown index="18"/>
      <Unknown index="21"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="15"/>
      <Unknown index="18"/>
      <Unknown index="21"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
