<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="FossenVehicle" guid="{3b9f1c52-7e0d-4a86-b1c4-5f2e8d9a6c17}"
  description="Planar 3-DOF vehicle after Fossen (2011): added mass, Coriolis-centripetal terms, coupled quadratic damping, thruster dead band"
  generationTool="dock-cosim fmus (Reference-FMUs style)" variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation modelIdentifier="FossenVehicle" canHandleVariableCommunicationStepSize="true"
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
    <!-- index 1 -->
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous" description="Simulation time">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="north" valueReference="1" causality="output" variability="continuous" initial="calculated" description="North position (state)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="east" valueReference="2" causality="output" variability="continuous" initial="calculated" description="East position (state)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="yaw" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Heading (state)">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="surge_velocity" valueReference="4" causality="output" variability="continuous" initial="calculated" description="Surge velocity over ground, body frame (state)">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="sway_velocity" valueReference="5" causality="output" variability="continuous" initial="calculated" description="Sway velocity over ground, body frame (state)">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="yaw_rate" valueReference="6" causality="output" variability="continuous" initial="calculated" description="Yaw rate (state)">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="force_surge" valueReference="7" causality="input" variability="continuous" description="Commanded surge force (before the dead band)">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="force_sway" valueReference="8" causality="input" variability="continuous" description="Commanded sway force (before the dead band)">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="moment_yaw" valueReference="9" causality="input" variability="continuous" description="Commanded yaw moment (before the dead band)">
      <Real unit="N.m" start="0"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="current_north" valueReference="10" causality="input" variability="continuous" description="Water current, North component (NED frame)">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="current_east" valueReference="11" causality="input" variability="continuous" description="Water current, East component (NED frame)">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="mass" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Rigid-body mass m">
      <Real unit="kg" start="8" min="0"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="inertia_z" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="Rigid-body yaw inertia I_z">
      <Real unit="kg.m2" start="0.8" min="0"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="x_g" valueReference="14" causality="parameter" variability="fixed" initial="exact" description="Centre of gravity ahead of the body origin">
      <Real unit="m" start="0.05"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="X_udot" valueReference="15" causality="parameter" variability="fixed" initial="exact" description="Added mass, surge (SNAME, negative)">
      <Real unit="kg" start="-2"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="Y_vdot" valueReference="16" causality="parameter" variability="fixed" initial="exact" description="Added mass, sway (SNAME, negative)">
      <Real unit="kg" start="-3"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="Y_rdot" valueReference="17" causality="parameter" variability="fixed" initial="exact" description="Added mass, sway from yaw acceleration">
      <Real unit="kg.m" start="-0.2"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="N_vdot" valueReference="18" causality="parameter" variability="fixed" initial="exact" description="Added mass, yaw from sway acceleration">
      <Real unit="kg.m" start="-0.2"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="N_rdot" valueReference="19" causality="parameter" variability="fixed" initial="exact" description="Added inertia, yaw (SNAME, negative)">
      <Real unit="kg.m2" start="-0.25"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="d_u" valueReference="20" causality="parameter" variability="fixed" initial="exact" description="Linear damping, surge">
      <Real unit="kg/s" start="30" min="0"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="d_v" valueReference="21" causality="parameter" variability="fixed" initial="exact" description="Linear damping, sway">
      <Real unit="kg/s" start="30" min="0"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="d_r" valueReference="22" causality="parameter" variability="fixed" initial="exact" description="Linear damping, yaw">
      <Real unit="kg.m2/s" start="1" min="0"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="d_vr" valueReference="23" causality="parameter" variability="fixed" initial="exact" description="Linear damping, sway force from yaw rate">
      <Real unit="kg.m/s" start="0.5" min="0"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="d_rv" valueReference="24" causality="parameter" variability="fixed" initial="exact" description="Linear damping, yaw moment from sway velocity">
      <Real unit="kg.m/s" start="0.5" min="0"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="d_uu" valueReference="25" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, surge">
      <Real unit="kg/m" start="5" min="0"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="d_vv" valueReference="26" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, sway">
      <Real unit="kg/m" start="8" min="0"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="d_rr" valueReference="27" causality="parameter" variability="fixed" initial="exact" description="Quadratic damping, yaw">
      <Real unit="kg.m2" start="0.5" min="0"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="deadband_force" valueReference="28" causality="parameter" variability="fixed" initial="exact" description="Thruster dead band on the surge and sway forces">
      <Real unit="N" start="0.1" min="0"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="deadband_moment" valueReference="29" causality="parameter" variability="fixed" initial="exact" description="Thruster dead band on the yaw moment">
      <Real unit="N.m" start="0.02" min="0"/>
    </ScalarVariable>
    <!-- index 31 -->
    <ScalarVariable name="initial_north" valueReference="30" causality="parameter" variability="fixed" initial="exact" description="Initial North position">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 32 -->
    <ScalarVariable name="initial_east" valueReference="31" causality="parameter" variability="fixed" initial="exact" description="Initial East position">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 33 -->
    <ScalarVariable name="initial_yaw" valueReference="32" causality="parameter" variability="fixed" initial="exact" description="Initial heading">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 34 -->
    <ScalarVariable name="initial_surge_velocity" valueReference="33" causality="parameter" variability="fixed" initial="exact" description="Initial surge velocity">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 35 -->
    <ScalarVariable name="initial_sway_velocity" valueReference="34" causality="parameter" variability="fixed" initial="exact" description="Initial sway velocity">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 36 -->
    <ScalarVariable name="initial_yaw_rate" valueReference="35" causality="parameter" variability="fixed" initial="exact" description="Initial yaw rate">
      <Real unit="rad/s" start="0"/>
    </ScalarVariable>
    <!-- index 37 -->
    <ScalarVariable name="substeps" valueReference="100" causality="parameter" variability="fixed" initial="exact" description="Internal RK4 substeps per communication step">
      <Integer start="2" min="1"/>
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
