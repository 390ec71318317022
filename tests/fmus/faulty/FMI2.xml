<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Faulty" guid="{3f6b2a1c-9d4e-4c7a-b8e5-faulty000023}"
  description="Vehicle3DOF with a fault injected at fault_time (tests only)"
  generationTool="dock-cosim fmus (Reference-FMUs style)" variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="Faulty" canHandleVariableCommunicationStepSize="true"
    canNotUseMemoryManagementFunctions="true">
    <SourceFiles>
      <File name="model.c"/>
      <File name="cosimulation.c"/>
      <File name="fmi2Functions.c"/>
    </SourceFiles>
  </CoSimulation>

  <UnitDefinitions>
    <Unit name="m">
      <BaseUnit m="1"/>
    </Unit>
    <Unit name="rad">
      <BaseUnit rad="1"/>
    </Unit>
    <Unit name="m/s">
      <BaseUnit m="1" s="-1"/>
    </Unit>
    <Unit name="rad/s">
      <BaseUnit rad="1" s="-1"/>
    </Unit>
    <Unit name="N">
      <BaseUnit kg="1" m="1" s="-2"/>
    </Unit>
    <Unit name="N.m">
      <BaseUnit kg="1" m="2" s="-2"/>
    </Unit>
    <Unit name="kg">
      <BaseUnit kg="1"/>
    </Unit>
    <Unit name="kg.m2">
      <BaseUnit kg="1" m="2"/>
    </Unit>
    <Unit name="kg/s">
      <BaseUnit kg="1" s="-1"/>
    </Unit>
    <Unit name="kg.m2/s">
      <BaseUnit kg="1" m="2" s="-1"/>
    </Unit>
    <Unit name="kg/m">
      <BaseUnit kg="1" m="-1"/>
    </Unit>
    <Unit name="s">
      <BaseUnit s="1"/>
    </Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.001"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="N" valueReference="1" causality="output" variability="continuous" initial="calculated" description="North position (state)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="E" valueReference="2" causality="output" variability="continuous" initial="calculated" description="East position (state)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="psi" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Heading (yaw) angle (state)">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="u" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Surge velocity (state)">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="v" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Sway velocity (state)">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="r" valueReference="6" causality="output" variability="continuous" initial="calculated" description="Yaw rate (state)">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="tau_X" valueReference="7" causality="input" variability="continuous" description="Surge force">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="tau_Y" valueReference="8" causality="input" variability="continuous" description="Sway force">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="tau_N" valueReference="9" causality="input" variability="continuous" description="Yaw moment">
      <Real unit="N.m" start="0"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="current_N" valueReference="10" causality="input" variability="continuous" description="Water current, North component (NED frame)">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="current_E" valueReference="11" causality="input" variability="continuous" description="Water current, East component (NED frame)">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="m11" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Inertia (incl. added mass), surge">
      <Real unit="kg" start="10" min="0"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="m22" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="Inertia (incl. added mass), sway">
      <Real unit="kg" start="10" min="0"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="m33" valueReference="14" causality="parameter" variability="fixed" initial="exact" description="Inertia (incl. added mass), yaw">
      <Real unit="kg.m2" start="1" min="0"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="d11" valueReference="15" causality="parameter" variability="fixed" initial="exact" description="Linear damping, surge">
      <Real unit="kg/s" start="30" min="0"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="d22" valueReference="16" causality="parameter" variability="fixed" initial="exact" description="Linear damping, sway">
      <Real unit="kg/s" start="30" min="0"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="d33" valueReference="17" causality="parameter" variability="fixed" initial="exact" description="Linear damping, yaw">
      <Real unit="kg.m2/s" start="1" min="0"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="dq11" valueReference="18" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, surge (dq |nu_r| nu_r)">
      <Real unit="kg/m" start="0" min="0"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="dq22" valueReference="19" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, sway (dq |nu_r| nu_r)">
      <Real unit="kg/m" start="0" min="0"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="dq33" valueReference="20" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, yaw (dq |nu_r| nu_r)">
      <Real unit="kg.m2" start="0" min="0"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="N0" valueReference="21" causality="parameter" variability="fixed" initial="exact" description="Initial North position">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="E0" valueReference="22" causality="parameter" variability="fixed" initial="exact" description="Initial East position">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="psi0" valueReference="23" causality="parameter" variability="fixed" initial="exact" description="Initial heading">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="u0" valueReference="24" causality="parameter" variability="fixed" initial="exact" description="Initial surge velocity">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="v0" valueReference="25" causality="parameter" variability="fixed" initial="exact" description="Initial sway velocity">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="r0" valueReference="26" causality="parameter" variability="fixed" initial="exact" description="Initial yaw rate">
      <Real unit="rad/s" start="0"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="fault_time" valueReference="27" causality="parameter" variability="fixed" initial="exact" description="When the fault of mode happens">
      <Real unit="s" start="0"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="substeps" valueReference="100" causality="parameter" variability="fixed" initial="exact" description="Internal RK4 substeps per communication step">
      <Integer start="1" min="1"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="mode" valueReference="101" causality="parameter" variability="fixed" initial="exact" description="0 none, 1 segfault, 2 abort, 3 exit(3), 4 hang">
      <Integer start="0" min="0" max="4"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="2"/>
      <Unknown index="3"/>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2"/>
      <Unknown index="3"/>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
