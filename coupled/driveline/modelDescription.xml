<?xml version="1.0" encoding="UTF-8"?>
<!-- Driveline: the stand-in driveline FMU of the coupling example (issue 7). Written by hand,
     like a foreign tool would ship it; driveline.c checks the guid below at fmi2Instantiate.
     The equations are documented in driveline_model.c and in coupled/README.md. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Driveline"
  guid="{19de1b17-8cdb-4afe-b070-a77325dbb82f}"
  description="Stand-in driveline: longitudinal vehicle with a driver schedule (hold, brake, throttle), engine torque and power limits, one gear, brakes, rolling and aero resistance, and tire forces limited by mu times the suspension model's axle loads"
  author="halfcar-fmu"
  version="0.1.0"
  generationTool="hand-written C (halfcar-fmu coupled/driveline)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Driveline"
    canHandleVariableCommunicationStepSize="true"
    canInterpolateInputs="false"
    maxOutputDerivativeOrder="0"
    canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false"/>

  <UnitDefinitions>
    <Unit name="1"><BaseUnit/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m2"><BaseUnit m="2"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/><DisplayUnit name="km/h" factor="3.6"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="kg/m3"><BaseUnit kg="1" m="-3"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="W"><BaseUnit kg="1" m="2" s="-3"/></Unit>
  </UnitDefinitions>

  <LogCategories>
    <Category name="logEvents" description="Initialisation, driver mode changes (hold, brake, throttle, coast) and standstill"/>
    <Category name="logStatusError" description="Calls refused with fmi2Error: wrong state, bad argument, unknown value reference, failed step"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.001"/>

  <ModelVariables>
    <!-- Parameters: index = value reference = 1..22 -->
    <ScalarVariable name="vehicle_mass" valueReference="1" causality="parameter" variability="fixed" initial="exact"
      description="Total vehicle mass m (body 1700 + wheels 100 + 80)">
      <Real unit="kg" start="1880" min="1"/>
    </ScalarVariable>
    <ScalarVariable name="sprung_mass" valueReference="2" causality="parameter" variability="fixed" initial="exact"
      description="Body mass whose inertia pitches the body: pitch_moment = sprung_mass*a*cg_height (at most vehicle_mass)">
      <Real unit="kg" start="1700" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="cg_height" valueReference="3" causality="parameter" variability="fixed" initial="exact"
      description="Body CG height above the pitch centre">
      <Real unit="m" start="0.55" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="wheel_radius" valueReference="4" causality="parameter" variability="fixed" initial="exact"
      description="Rolling radius r">
      <Real unit="m" start="0.3" min="0.01"/>
    </ScalarVariable>
    <ScalarVariable name="engine_torque_max" valueReference="5" causality="parameter" variability="fixed" initial="exact"
      description="Engine torque at full throttle (below the power corner)">
      <Real unit="N.m" start="250" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="gear_ratio" valueReference="6" causality="parameter" variability="fixed" initial="exact"
      description="Overall ratio engine to wheel (one gear, no losses)">
      <Real unit="1" start="12" min="0.1"/>
    </ScalarVariable>
    <ScalarVariable name="engine_power_max" valueReference="7" causality="parameter" variability="fixed" initial="exact"
      description="Engine power limit: engine torque falls as P/omega above the corner speed">
      <Real unit="W" start="100000" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="brake_torque_max" valueReference="8" causality="parameter" variability="fixed" initial="exact"
      description="Total brake torque at the wheels at brake level 1">
      <Real unit="N.m" start="6000" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="brake_share_front" valueReference="9" causality="parameter" variability="fixed" initial="exact"
      description="Share of the brake torque on the front axle">
      <Real unit="1" start="0.65" min="0" max="1"/>
    </ScalarVariable>
    <ScalarVariable name="drive_share_front" valueReference="10" causality="parameter" variability="fixed" initial="exact"
      description="Share of the drive torque on the front axle (0 = rear-wheel drive)">
      <Real unit="1" start="0" min="0" max="1"/>
    </ScalarVariable>
    <ScalarVariable name="friction_coefficient" valueReference="11" causality="parameter" variability="fixed" initial="exact"
      description="Tire-road mu: each axle's longitudinal force is limited to mu*max(tire_load, 0)">
      <Real unit="1" start="1" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="rolling_resistance" valueReference="12" causality="parameter" variability="fixed" initial="exact"
      description="Rolling-resistance coefficient c_rr: force c_rr*m*g while moving, static at rest">
      <Real unit="1" start="0.012" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="drag_area" valueReference="13" causality="parameter" variability="fixed" initial="exact"
      description="Aerodynamic drag area Cd*A: drag force 0.5*rho*CdA*v^2">
      <Real unit="m2" start="0.7" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="air_density" valueReference="14" causality="parameter" variability="fixed" initial="exact"
      description="Air density rho">
      <Real unit="kg/m3" start="1.2" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="initial_speed" valueReference="15" causality="parameter" variability="fixed" initial="exact"
      description="Speed at the start time (start of the speed state)">
      <Real unit="m/s" start="0" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="hold_until" valueReference="16" causality="parameter" variability="fixed" initial="exact"
      description="Driver schedule: before this time the driver holds the initial speed (drive torque balances rolling and aero resistance)">
      <Real unit="s" start="0"/>
    </ScalarVariable>
    <ScalarVariable name="brake_start_time" valueReference="17" causality="parameter" variability="fixed" initial="exact"
      description="Driver schedule: braking starts at this time (not before hold_until) and lasts until the speed falls to brake_release_speed">
      <Real unit="s" start="1e9"/>
    </ScalarVariable>
    <ScalarVariable name="brake_level" valueReference="18" causality="parameter" variability="fixed" initial="exact"
      description="Driver schedule: brake demand while braking, as a fraction of brake_torque_max">
      <Real unit="1" start="0" min="0" max="1"/>
    </ScalarVariable>
    <ScalarVariable name="brake_release_speed" valueReference="19" causality="parameter" variability="fixed" initial="exact"
      description="Driver schedule: braking ends for good when the speed falls to this value (latched: never brakes again)">
      <Real unit="m/s" start="0" min="0"/>
    </ScalarVariable>
    <ScalarVariable name="throttle_level" valueReference="20" causality="parameter" variability="fixed" initial="exact"
      description="Driver schedule: throttle while accelerating, as a fraction of engine_torque_max">
      <Real unit="1" start="0" min="0" max="1"/>
    </ScalarVariable>
    <ScalarVariable name="throttle_start_time" valueReference="21" causality="parameter" variability="fixed" initial="exact"
      description="Driver schedule: from this time the driver accelerates at throttle_level when not holding and not braking (else coasts)">
      <Real unit="s" start="0"/>
    </ScalarVariable>
    <ScalarVariable name="internal_step" valueReference="22" causality="parameter" variability="fixed" initial="exact"
      description="Fixed internal Runge-Kutta 4 substep (the last one of a step is shortened to land on it)">
      <Real unit="s" start="1e-4" min="1e-6" max="1e-3"/>
    </ScalarVariable>
    <!-- Inputs: index 23, 24 -->
    <ScalarVariable name="tire_load_front" valueReference="30" causality="input" variability="continuous"
      description="Total front-axle vertical tire load from the suspension model (limits the front tire force to mu times it)">
      <Real unit="N" start="7775.3"/>
    </ScalarVariable>
    <ScalarVariable name="tire_load_rear" valueReference="31" causality="input" variability="continuous"
      description="Total rear-axle vertical tire load from the suspension model (limits the rear tire force to mu times it)">
      <Real unit="N" start="10667.7"/>
    </ScalarVariable>
    <!-- Outputs: index 25..32 -->
    <ScalarVariable name="vehicle_speed" valueReference="40" causality="output" variability="continuous" initial="calculated"
      description="Longitudinal vehicle speed, never negative (the suspension model's vehicle_speed input)">
      <Real unit="m/s" displayUnit="km/h"/>
    </ScalarVariable>
    <ScalarVariable name="pitch_moment" valueReference="41" causality="output" variability="continuous" initial="calculated"
      description="Body pitch moment from the longitudinal acceleration through the CG height, sprung_mass*a*cg_height, nose up positive: braking pitches the nose down">
      <Real unit="N.m"/>
    </ScalarVariable>
    <ScalarVariable name="longitudinal_acceleration" valueReference="42" causality="output" variability="continuous" initial="calculated"
      description="Longitudinal acceleration dv/dt (0 while held at standstill)">
      <Real unit="m/s2"/>
    </ScalarVariable>
    <ScalarVariable name="distance" valueReference="43" causality="output" variability="continuous" initial="calculated"
      description="Distance travelled since the start time">
      <Real unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="tire_force_front" valueReference="44" causality="output" variability="continuous" initial="calculated"
      description="Longitudinal tire force on the front axle, forward positive, after the mu limit">
      <Real unit="N"/>
    </ScalarVariable>
    <ScalarVariable name="tire_force_rear" valueReference="45" causality="output" variability="continuous" initial="calculated"
      description="Longitudinal tire force on the rear axle, forward positive, after the mu limit">
      <Real unit="N"/>
    </ScalarVariable>
    <ScalarVariable name="drive_torque" valueReference="46" causality="output" variability="continuous" initial="calculated"
      description="Drive torque at the wheels (both axles) before the mu limit">
      <Real unit="N.m"/>
    </ScalarVariable>
    <ScalarVariable name="brake_torque" valueReference="47" causality="output" variability="continuous" initial="calculated"
      description="Brake torque at the wheels (both axles) before the mu limit">
      <Real unit="N.m"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <!-- speed and distance are states; the torques follow from the speed and the schedule;
           the mu limit makes acceleration, pitch moment and tire forces feed through the loads -->
      <Unknown index="25" dependencies=""/>
      <Unknown index="26" dependencies="23 24" dependenciesKind="dependent dependent"/>
      <Unknown index="27" dependencies="23 24" dependenciesKind="dependent dependent"/>
      <Unknown index="28" dependencies=""/>
      <Unknown index="29" dependencies="23" dependenciesKind="dependent"/>
      <Unknown index="30" dependencies="24" dependenciesKind="dependent"/>
      <Unknown index="31" dependencies=""/>
      <Unknown index="32" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="25"/>
      <Unknown index="26"/>
      <Unknown index="27"/>
      <Unknown index="28"/>
      <Unknown index="29"/>
      <Unknown index="30"/>
      <Unknown index="31"/>
      <Unknown index="32"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
