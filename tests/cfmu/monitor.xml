<?xml version="1.0" encoding="UTF-8"?>
<!-- A monitor FMU for cradle's sixth-FMU test (tests/cfmu/monitor.c): six Real inputs, the skull
     pose, appended to the file named by the String parameter `log` at each fmi2DoStep. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Monitor"
  guid="{0b7f3c52-6a1e-4d8b-9e25-3c4f5a6b7d80}"
  description="Logs the skull pose it is given at each step"
  generationTool="hand-written (cradle sixth-FMU test)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="monitor" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logError"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="3" stepSize="1"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="skull_rx" valueReference="0" causality="input" variability="continuous" description="skull pose, rx">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- 2 --><ScalarVariable name="skull_ry" valueReference="1" causality="input" variability="continuous" description="skull pose, ry">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- 3 --><ScalarVariable name="skull_rz" valueReference="2" causality="input" variability="continuous" description="skull pose, rz">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- 4 --><ScalarVariable name="skull_tx" valueReference="3" causality="input" variability="continuous" description="skull pose, tx">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- 5 --><ScalarVariable name="skull_ty" valueReference="4" causality="input" variability="continuous" description="skull pose, ty">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- 6 --><ScalarVariable name="skull_tz" valueReference="5" causality="input" variability="continuous" description="skull pose, tz">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- 7 --><ScalarVariable name="log" valueReference="0" causality="parameter" variability="fixed" initial="exact" description="the file each fmi2DoStep appends its inputs to">
      <String start=""/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure/>
</fmiModelDescription>
