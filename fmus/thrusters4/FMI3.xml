<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Thrusters4" instantiationToken="{8c4e810f-3df3-4a00-8276-176fa3c91702}"
  description="Four horizontal vectored thrusters: thrust curve, first-order lag, saturation, allocation map"
  generationTool="dock-cosim fmus (Reference-FMUs style)" variableNamingConvention="flat">

  <CoSimulation modelIdentifier="Thrusters4" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="false" canSerializeFMUState="false" providesIntermediateUpdate="false"
    hasEventMode="false"/>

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
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time" unit="s"/>
    <Float64 name="thrust1" valueReference="1" causality="output" variability="continuous" initial="calculated" description="Thrust of thruster 1" unit="N"/>
    <Float64 name="thrust2" valueReference="2" causality="output" variability="continuous" initial="calculated" description="Thrust of thruster 2" unit="N"/>
    <Float64 name="thrust3" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Thrust of thruster 3" unit="N"/>
    <Float64 name="thrust4" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Thrust of thruster 4" unit="N"/>
    <Float64 name="tau_X" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Surge force produced by the thrusters" unit="N"/>
    <Float64 name="tau_Y" valueReference="6" causality="output" variability="continuous" initial="calculated" description="Sway force produced by the thrusters" unit="N"/>
    <Float64 name="tau_N" valueReference="7" causality="output" variability="continuous" initial="calculated" description="Yaw moment produced by the thrusters" unit="N.m"/>
    <Float64 name="cmd1" valueReference="8" causality="input" variability="continuous" description="Normalized command of thruster 1 (saturated to [-1, 1])" start="0"/>
    <Float64 name="cmd2" valueReference="9" causality="input" variability="continuous" description="Normalized command of thruster 2 (saturated to [-1, 1])" start="0"/>
    <Float64 name="cmd3" valueReference="10" causality="input" variability="continuous" description="Normalized command of thruster 3 (saturated to [-1, 1])" start="0"/>
    <Float64 name="cmd4" valueReference="11" causality="input" variability="continuous" description="Normalized command of thruster 4 (saturated to [-1, 1])" start="0"/>
    <Float64 name="x1" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 1, body x (forward)" unit="m" start="0.2"/>
    <Float64 name="x2" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 2, body x (forward)" unit="m" start="0.2"/>
    <Float64 name="x3" valueReference="14" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 3, body x (forward)" unit="m" start="-0.2"/>
    <Float64 name="x4" valueReference="15" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 4, body x (forward)" unit="m" start="-0.2"/>
    <Float64 name="y1" valueReference="16" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 1, body y (starboard)" unit="m" start="0.15"/>
    <Float64 name="y2" valueReference="17" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 2, body y (starboard)" unit="m" start="-0.15"/>
    <Float64 name="y3" valueReference="18" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 3, body y (starboard)" unit="m" start="0.15"/>
    <Float64 name="y4" valueReference="19" causality="parameter" variability="fixed" initial="exact" description="Position of thruster 4, body y (starboard)" unit="m" start="-0.15"/>
    <Float64 name="angle1" valueReference="20" causality="parameter" variability="fixed" initial="exact" description="Thrust direction of thruster 1 in the body frame" unit="deg" start="-45"/>
    <Float64 name="angle2" valueReference="21" causality="parameter" variability="fixed" initial="exact" description="Thrust direction of thruster 2 in the body frame" unit="deg" start="45"/>
    <Float64 name="angle3" valueReference="22" causality="parameter" variability="fixed" initial="exact" description="Thrust direction of thruster 3 in the body frame" unit="deg" start="45"/>
    <Float64 name="angle4" valueReference="23" causality="parameter" variability="fixed" initial="exact" description="Thrust direction of thruster 4 in the body frame" unit="deg" start="-45"/>
    <Float64 name="max_forward" valueReference="24" causality="parameter" variability="fixed" initial="exact" description="Thrust at command +1" unit="N" start="8" min="0"/>
    <Float64 name="max_reverse" valueReference="25" causality="parameter" variability="fixed" initial="exact" description="Thrust magnitude at command -1" unit="N" start="6" min="0"/>
    <Float64 name="exponent" valueReference="26" causality="parameter" variability="fixed" initial="exact" description="Thrust curve exponent: F = F_max sign(c) |c|^exponent" start="1"/>
    <Float64 name="time_constant" valueReference="27" causality="parameter" variability="fixed" initial="exact" description="First-order lag of the thrust (0: no lag)" unit="s" start="0.03" min="0"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="1"/>
    <Output valueReference="2"/>
    <Output valueReference="3"/>
    <Output valueReference="4"/>
    <Output valueReference="5"/>
    <Output valueReference="6"/>
    <Output valueReference="7"/>
    <InitialUnknown valueReference="1"/>
    <InitialUnknown valueReference="2"/>
    <InitialUnknown valueReference="3"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="5"/>
    <InitialUnknown valueReference="6"/>
    <InitialUnknown valueReference="7"/>
  </ModelStructure>

</fmiModelDescription>
