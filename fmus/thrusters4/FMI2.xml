<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Thrusters4" guid="{8c4e810f-3df3-4a00-8276-176fa3c91702}"
  description="Four horizontal vectored thrusters: thrust curve, first-order lag, saturation, allocation map"
  generationTool="dock-cosim fmus (Reference-FMUs style)" variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="Thrusters4" canHandleVariableCommunicationStepSize="true"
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
    <Unit name="N">
      <BaseUnit kg="1" m="1" s="-2"/>
    </Unit>
    <Unit name="N.m">
      <BaseUnit kg="1" m="2" s="-2"/>
    </Unit>
    <Unit name="s">
      <BaseUnit s="1"/>
    </Unit>
    <Unit name="deg">
      <BaseUnit rad="1" factor="0.017453292519943295"/>
    </Unit>
  </UnitDefinitions>

  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.001"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="thrust1" valueReference="1" causality="output" variability="continuous" initial="calculated" description="Thrust of thruster 1">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="thrust2" valueReference="2" causality="output" variability="continuous" initial="calculated" description="Thrust of thruster 2">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="thrust3" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Thrust of thruster 3">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="thrust4" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Thrust of thruster 4">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="tau_X" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Surge force produced by the thrusters">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="tau_Y" valueReference="6" causality="output" variability="continuous" initial="calculated" description="Sway force produced by the thrusters">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="tau_N" valueReference="7" causality="output" variability="continuous" initial="calculated" description="Yaw moment produced by the thrusters">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="cmd1" valueReference="8" causality="input" variability="continuous" description="Normalized command of thruster 1 (saturated to [-1, 1])">
      <Real start="0"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="cmd2" valueReference="9" causality="input" variability="continuous" description="Normalized command of thruster 2 (saturated to [-1, 1])">
      <Real start="0"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="cmd3" valueReference="10" causality="input" variability="continuous" description="Normalized command of thruster 3 (saturated to [-1, 1])">
      <Real start="0"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="cmd4" valueReference="11" causality="input" variability="continuous" description="Normalized command of thruster 4 (saturated to [-1, 1])">
      <Real start="0"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="x1" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 1, body x (forward)">
      <Real unit="m" start="0.2"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="x2" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 2, body x (forward)">
      <Real unit="m" start="0.2"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="x3" valueReference="14" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 3, body x (forward)">
      <Real unit="m" start="-0.2"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="x4" valueReference="15" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 4, body x (forward)">
      <Real unit="m" start="-0.2"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="y1" valueReference="16" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 1, body y (starboard)">
      <Real unit="m" start="0.15"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="y2" valueReference="17" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 2, body y (starboard)">
      <Real unit="m" start="-0.15"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="y3" valueReference="18" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 3, body y (starboard)">
      <Real unit="m" start="0.15"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="y4" valueReference="19" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 4, body y (starboard)">
      <Real unit="m" start="-0.15"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="angle1" valueReference="20" causality="parameter" variability="fixed" initial="exact" description="Thrust direction of thruster 1 in the body frame">
      <Real unit="deg" start="-45"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="angle2" valueReference="21" causality="parameter" variability="fixed" initial="exact" description="Thrust direction of thruster 2 in the body frame">
      <Real unit="deg" start="45"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="angle3" valueReference="22" causality="parameter" variability="fixed" initial="exact" description="Thrust direction of thruster 3 in the body frame">
      <Real unit="deg" start="45"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="angle4" valueReference="23" causality="parameter" variability="fixed" initial="exact" description="Thrust direction of thruster 4 in the body frame">
      <Real unit="deg" start="-45"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="max_forward" valueReference="24" causality="parameter" variability="fixed" initial="exact" description="Thrust at command +1">
      <Real unit="N" start="8" min="0"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="max_reverse" valueReference="25" causality="parameter" variability="fixed" initial="exact" description="Thrust magnitude at command -1">
      <Real unit="N" start="6" min="0"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="exponent" valueReference="26" causality="parameter" variability="fixed" initial="exact" description="Thrust curve exponent: F = F_max sign(c) |c|^exponent">
      <Real start="1"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="time_constant" valueReference="27" causality="parameter" variability="fixed" initial="exact" description="First-order lag of the thrust (0: no lag)">
      <Real unit="s" start="0.03" min="0"/>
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
      <Unknown index="8"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2"/>
      <Unknown index="3"/>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
