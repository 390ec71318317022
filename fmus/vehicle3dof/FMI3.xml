<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Vehicle3DOF" instantiationToken="{8c4e810f-3df3-4a00-8276-176fa3c91701}"
  description="Planar 3-DOF underwater vehicle (eqs. 3-4): RK4 with the inputs held"
  generationTool="dock-cosim fmus (Reference-FMUs style)" variableNamingConvention="flat">

  <CoSimulation modelIdentifier="Vehicle3DOF" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="false" canSerializeFMUState="false" providesIntermediateUpdate="false"
    hasEventMode="false"/>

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
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time" unit="s"/>
    <Float64 name="N" valueReference="1" causality="output" variability="continuous" initial="calculated" description="North position (state)" unit="m"/>
    <Float64 name="E" valueReference="2" causality="output" variability="continuous" initial="calculated" description="East position (state)" unit="m"/>
    <Float64 name="psi" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Heading (yaw) angle (state)" unit="rad"/>
    <Float64 name="u" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Surge velocity (state)" unit="m/s"/>
    <Float64 name="v" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Sway velocity (state)" unit="m/s"/>
    <Float64 name="r" valueReference="6" causality="output" variability="continuous" initial="calculated" description="Yaw rate (state)" unit="rad/s"/>
    <Float64 name="tau_X" valueReference="7" causality="input" variability="continuous" description="Surge force" unit="N" start="0"/>
    <Float64 name="tau_Y" valueReference="8" causality="input" variability="continuous" description="Sway force" unit="N" start="0"/>
    <Float64 name="tau_N" valueReference="9" causality="input" variability="continuous" description="Yaw moment" unit="N.m" start="0"/>
    <Float64 name="current_N" valueReference="10" causality="input" variability="continuous" description="Water current, North component (NED frame)" unit="m/s" start="0"/>
    <Float64 name="current_E" valueReference="11" causality="input" variability="continuous" description="Water current, East component (NED frame)" unit="m/s" start="0"/>
    <Float64 name="m11" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Inertia (incl. added mass), surge" unit="kg" start="10" min="0"/>
    <Float64 name="m22" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="Inertia (incl. added mass), sway" unit="kg" start="10" min="0"/>
    <Float64 name="m33" valueReference="14" causality="parameter" variability="fixed" initial="exact" description="Inertia (incl. added mass), yaw" unit="kg.m2" start="1" min="0"/>
    <Float64 name="d11" valueReference="15" causality="parameter" variability="fixed" initial="exact" description="Linear damping, surge" unit="kg/s" start="30" min="0"/>
    <Float64 name="d22" valueReference="16" causality="parameter" variability="fixed" initial="exact" description="Linear damping, sway" unit="kg/s" start="30" min="0"/>
    <Float64 name="d33" valueReference="17" causality="parameter" variability="fixed" initial="exact" description="Linear damping, yaw" unit="kg.m2/s" start="1" min="0"/>
    <Float64 name="dq11" valueReference="18" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, surge (dq |nu_r| nu_r)" unit="kg/m" start="0" min="0"/>
    <Float64 name="dq22" valueReference="19" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, sway (dq |nu_r| nu_r)" unit="kg/m" start="0" min="0"/>
    <Float64 name="dq33" valueReference="20" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, yaw (dq |nu_r| nu_r)" unit="kg.m2" start="0" min="0"/>
    <Float64 name="N0" valueReference="21" causality="parameter" variability="fixed" initial="exact" description="Initial North position" unit="m" start="0"/>
    <Float64 name="E0" valueReference="22" causality="parameter" variability="fixed" initial="exact" description="Initial East position" unit="m" start="0"/>
    <Float64 name="psi0" valueReference="23" causality="parameter" variability="fixed" initial="exact" description="Initial heading" unit="rad" start="0"/>
    <Float64 name="u0" valueReference="24" causality="parameter" variability="fixed" initial="exact" description="Initial surge velocity" unit="m/s" start="0"/>
    <Float64 name="v0" valueReference="25" causality="parameter" variability="fixed" initial="exact" description="Initial sway velocity" unit="m/s" start="0"/>
    <Float64 name="r0" valueReference="26" causality="parameter" variability="fixed" initial="exact" description="Initial yaw rate" unit="rad/s" start="0"/>
    <Int32 name="substeps" valueReference="100" causality="parameter" variability="fixed" initial="exact" description="Internal RK4 substeps per communication step" start="1" min="1"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="1"/>
    <Output valueReference="2"/>
    <Output valueReference="3"/>
    <Output valueReference="4"/>
    <Output valueReference="5"/>
    <Output valueReference="6"/>
    <InitialUnknown valueReference="1"/>
    <InitialUnknown valueReference="2"/>
    <InitialUnknown valueReference="3"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="5"/>
    <InitialUnknown valueReference="6"/>
  </ModelStructure>

</fmiModelDescription>
