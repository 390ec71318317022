<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="FossenVehicle" instantiationToken="{3b9f1c52-7e0d-4a86-b1c4-5f2e8d9a6c17}"
  description="Planar 3-DOF vehicle after Fossen (2011): added mass, Coriolis-centripetal terms, coupled quadratic damping, thruster dead band"
  generationTool="dock-cosim fmus (Reference-FMUs style)" variableNamingConvention="flat">

  <CoSimulation modelIdentifier="FossenVehicle" canHandleVariableCommunicationStepSize="true"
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
    <Unit name="kg.m">
      <BaseUnit kg="1" m="1"/>
    </Unit>
    <Unit name="kg.m2">
      <BaseUnit kg="1" m="2"/>
    </Unit>
    <Unit name="kg/s">
      <BaseUnit kg="1" s="-1"/>
    </Unit>
    <Unit name="kg.m/s">
      <BaseUnit kg="1" m="1" s="-1"/>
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
    <Float64 name="north" valueReference="1" causality="output" variability="continuous" initial="calculated" description="North position (state)" unit="m"/>
    <Float64 name="east" valueReference="2" causality="output" variability="continuous" initial="calculated" description="East position (state)" unit="m"/>
    <Float64 name="yaw" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Heading (state)" unit="rad"/>
    <Float64 name="surge_velocity" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Surge velocity over ground, body frame (state)" unit="m/s"/>
    <Float64 name="sway_velocity" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Sway velocity over ground, body frame (state)" unit="m/s"/>
    <Float64 name="yaw_rate" valueReference="6" causality="output" variability="continuous" initial="calculated" description="Yaw rate (state)" unit="rad/s"/>
    <Float64 name="force_surge" valueReference="7" causality="input" variability="continuous" description="Commanded surge force (before the dead band)" unit="N" start="0"/>
    <Float64 name="force_sway" valueReference="8" causality="input" variability="continuous" description="Commanded sway force (before the dead band)" unit="N" start="0"/>
    <Float64 name="moment_yaw" valueReference="9" causality="input" variability="continuous" description="Commanded yaw moment (before the dead band)" unit="N.m" start="0"/>
    <Float64 name="current_north" valueReference="10" causality="input" variability="continuous" description="Water current, North component (NED frame)" unit="m/s" start="0"/>
    <Float64 name="current_east" valueReference="11" causality="input" variability="continuous" description="Water current, East component (NED frame)" unit="m/s" start="0"/>
    <Float64 name="mass" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Rigid-body mass m" unit="kg" start="8" min="0"/>
    <Float64 name="inertia_z" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="Rigid-body yaw inertia I_z" unit="kg.m2" start="0.8" min="0"/>
    <Float64 name="x_g" valueReference="14" causality="parameter" variability="fixed" initial="exact" description="Centre of gravity ahead of the body origin" unit="m" start="0.05"/>
    <Float64 name="X_udot" valueReference="15" causality="parameter" variability="fixed" initial="exact" description="Added mass, surge (SNAME, negative)" unit="kg" start="-2"/>
    <Float64 name="Y_vdot" valueReference="16" causality="parameter" variability="fixed" initial="exact" description="Added mass, sway (SNAME, negative)" unit="kg" start="-3"/>
    <Float64 name="Y_rdot" valueReference="17" causality="parameter" variability="fixed" initial="exact" description="Added mass, sway from yaw acceleration" unit="kg.m" start="-0.2"/>
    <Float64 name="N_vdot" valueReference="18" causality="parameter" variability="fixed" initial="exact" description="Added mass, yaw from sway acceleration" unit="kg.m" start="-0.2"/>
    <Float64 name="N_rdot" valueReference="19" causality="parameter" variability="fixed" initial="exact" description="Added inertia, yaw (SNAME, negative)" unit="kg.m2" start="-0.25"/>
    <Float64 name="d_u" valueReference="20" causality="parameter" variability="fixed" initial="exact" description="Linear damping, surge" unit="kg/s" start="30" min="0"/>
    <Float64 name="d_v" valueReference="21" causality="parameter" variability="fixed" initial="exact" description="Linear damping, sway" unit="kg/s" start="30" min="0"/>
    <Float64 name="d_r" valueReference="22" causality="parameter" variability="fixed" initial="exact" description="Linear damping, yaw" unit="kg.m2/s" start="1" min="0"/>
    <Float64 name="d_vr" valueReference="23" causality="parameter" variability="fixed" initial="exact" description="Linear damping, sway force from yaw rate" unit="kg.m/s" start="0.5" min="0"/>
    <Float64 name="d_rv" valueReference="24" causality="parameter" variability="fixed" initial="exact" description="Linear damping, yaw moment from sway velocity" unit="kg.m/s" start="0.5" min="0"/>
    <Float64 name="d_uu" valueReference="25" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, surge" unit="kg/m" start="5" min="0"/>
    <Float64 name="d_vv" valueReference="26" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, sway" unit="kg/m" start="8" min="0"/>
    <Float64 name="d_rr" valueReference="27" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, yaw" unit="kg.m2" start="0.5" min="0"/>
    <Float64 name="deadband_force" valueReference="28" causality="parameter" variability="fixed" initial="exact" description="Thruster dead band on the surge and sway forces" unit="N" start="0.1" min="0"/>
    <Float64 name="deadband_moment" valueReference="29" causality="parameter" variability="fixed" initial="exact" description="Thruster dead band on the yaw moment" unit="N.m" start="0.02" min="0"/>
    <Float64 name="initial_north" valueReference="30" causality="parameter" variability="fixed" initial="exact" description="Initial North position" unit="m" start="0"/>
    <Float64 name="initial_east" valueReference="31" causality="parameter" variability="fixed" initial="exact" description="Initial East position" unit="m" start="0"/>
    <Float64 name="initial_yaw" valueReference="32" causality="parameter" variability="fixed" initial="exact" description="Initial heading" unit="rad" start="0"/>
    <Float64 name="initial_surge_velocity" valueReference="33" causality="parameter" variability="fixed" initial="exact" description="Initial surge velocity" unit="m/s" start="0"/>
    <Float64 name="initial_sway_velocity" valueReference="34" causality="parameter" variability="fixed" initial="exact" description="Initial sway velocity" unit="m/s" start="0"/>
    <Float64 name="initial_yaw_rate" valueReference="35" causality="parameter" variability="fixed" initial="exact" description="Initial yaw rate" unit="rad/s" start="0"/>
    <Int32 name="substeps" valueReference="100" causality="parameter" variability="fixed" initial="exact" description="Internal RK4 substeps per communication step" start="2" min="1"/>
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
