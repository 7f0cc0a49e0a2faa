<?xml version="1.0" encoding="UTF-8"?>
<!-- A "vendor's" couch FMU for cradle's drop-in test (tests/cfmu/vendor_couch.c): only what
     fmus/couch/README.md requires, no saturated output, no seed, its own parameter names,
     and canBeInstantiatedOnlyOncePerProcess="true". Hand-written, as a vendor's would be. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="VendorCouch"
  guid="{5e0d7c1a-93b2-4c61-a0f4-7d2c8b1e4a55}"
  description="A deterministic 6-DOF couch: achieved = command clamped to the travel range"
  generationTool="hand-written (cradle vendor-couch test)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="vendor_couch"
    canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="true"/>
  <UnitDefinitions>
    <Unit name="rad">
      <BaseUnit rad="1"/>
      <DisplayUnit name="deg" factor="57.29577951308232"/>
    </Unit>
    <Unit name="m">
      <BaseUnit m="1"/>
      <DisplayUnit name="mm" factor="1000"/>
    </Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logError"/>
    <Category name="logStatusDiscard"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="3" stepSize="1"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="command_rx" valueReference="0" causality="input" variability="continuous" description="commanded pitch, about x (LR)">
      <Real unit="rad" displayUnit="deg" start="0"/>
    </ScalarVariable>
    <!-- 2 --><ScalarVariable name="command_ry" valueReference="1" causality="input" variability="continuous" description="commanded roll, about y (CC)">
      <Real unit="rad" displayUnit="deg" start="0"/>
    </ScalarVariable>
    <!-- 3 --><ScalarVariable name="command_rz" valueReference="2" causality="input" variability="continuous" description="commanded yaw, about z (AP)">
      <Real unit="rad" displayUnit="deg" start="0"/>
    </ScalarVariable>
    <!-- 4 --><ScalarVariable name="command_tx" valueReference="3" causality="input" variability="continuous" description="commanded translation along x (LR)">
      <Real unit="m" displayUnit="mm" start="0"/>
    </ScalarVariable>
    <!-- 5 --><ScalarVariable name="command_ty" valueReference="4" causality="input" variability="continuous" description="commanded translation along y (CC)">
      <Real unit="m" displayUnit="mm" start="0"/>
    </ScalarVariable>
    <!-- 6 --><ScalarVariable name="command_tz" valueReference="5" causality="input" variability="continuous" description="commanded translation along z (AP)">
      <Real unit="m" displayUnit="mm" start="0"/>
    </ScalarVariable>
    <!-- 7 --><ScalarVariable name="achieved_rx" valueReference="6" causality="output" variability="discrete" initial="calculated" description="achieved pitch, about x (LR)">
      <Real unit="rad" displayUnit="deg"/>
    </ScalarVariable>
    <!-- 8 --><ScalarVariable name="achieved_ry" valueReference="7" causality="output" variability="discrete" initial="calculated" description="achieved roll, about y (CC)">
      <Real unit="rad" displayUnit="deg"/>
    </ScalarVariable>
    <!-- 9 --><ScalarVariable name="achieved_rz" valueReference="8" causality="output" variability="discrete" initial="calculated" description="achieved yaw, about z (AP)">
      <Real unit="rad" displayUnit="deg"/>
    </ScalarVariable>
    <!-- 10 --><ScalarVariable name="achieved_tx" valueReference="9" causality="output" variability="discrete" initial="calculated" description="achieved translation along x (LR)">
      <Real unit="m" displayUnit="mm"/>
    </ScalarVariable>
    <!-- 11 --><ScalarVariable name="achieved_ty" valueReference="10" causality="output" variability="discrete" initial="calculated" description="achieved translation along y (CC)">
      <Real unit="m" displayUnit="mm"/>
    </ScalarVariable>
    <!-- 12 --><ScalarVariable name="achieved_tz" valueReference="11" causality="output" variability="discrete" initial="calculated" description="achieved translation along z (AP)">
      <Real unit="m" displayUnit="mm"/>
    </ScalarVariable>
    <!-- 13 --><ScalarVariable name="travel_rotation" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="half travel range of each rotation axis">
      <Real unit="rad" displayUnit="deg" min="0" start="0.05235987755982989"/>
    </ScalarVariable>
    <!-- 14 --><ScalarVariable name="travel_translation" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="half travel range of each translation axis">
      <Real unit="m" displayUnit="mm" min="0" start="0.05"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies=""/>
      <Unknown index="9" dependencies=""/>
      <Unknown index="10" dependencies=""/>
      <Unknown index="11" dependencies=""/>
      <Unknown index="12" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="7" dependencies="1"/>
      <Unknown index="8" dependencies="2"/>
      <Unknown index="9" dependencies="3"/>
      <Unknown index="10" dependencies="4"/>
      <Unknown index="11" dependencies="5"/>
      <Unknown index="12" dependencies="6"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
