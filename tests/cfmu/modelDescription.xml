<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Lag"
  guid="{8c4e810f-3df3-4a00-8276-176fa3c9f001}"
  description="First-order lag dx/dt = (gain*k*u - x)/tau, one explicit Euler step per doStep"
  generationTool="hand-written (cradle importer tests)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="lag"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"/>
  <UnitDefinitions>
    <Unit name="m">
      <BaseUnit m="1"/>
      <DisplayUnit name="mm" factor="1000"/>
    </Unit>
    <Unit name="s">
      <BaseUnit s="1"/>
    </Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logAll" description="every doStep"/>
    <Category name="logError" description="errors"/>
    <Category name="logStatusDiscard" description="discarded steps"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="2" stepSize="0.1"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="u" valueReference="0" causality="input" variability="continuous" description="lag input">
      <Real unit="m" displayUnit="mm" start="0"/>
    </ScalarVariable>
    <!-- 2 --><ScalarVariable name="k" valueReference="1" causality="input" variability="discrete" description="integer gain">
      <Integer start="1"/>
    </ScalarVariable>
    <!-- 3 --><ScalarVariable name="enable" valueReference="2" causality="input" variability="discrete" description="integrate only while true">
      <Boolean start="true"/>
    </ScalarVariable>
    <!-- 4 --><ScalarVariable name="tau" valueReference="3" causality="parameter" variability="fixed" initial="exact" description="time constant">
      <Real unit="s" start="0.5"/>
    </ScalarVariable>
    <!-- 5 --><ScalarVariable name="x0" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="initial state">
      <Real unit="m" displayUnit="mm" start="0"/>
    </ScalarVariable>
    <!-- 6 --><ScalarVariable name="x" valueReference="5" causality="output" variability="continuous" initial="calculated" description="lag state">
      <Real unit="m" displayUnit="mm"/>
    </ScalarVariable>
    <!-- 7 --><ScalarVariable name="steps" valueReference="6" causality="output" variability="discrete" initial="calculated" description="Euler steps taken">
      <Integer/>
    </ScalarVariable>
    <!-- 8 --><ScalarVariable name="positive" valueReference="7" causality="output" variability="discrete" initial="calculated" description="x &gt; 0">
      <Boolean/>
    </ScalarVariable>
    <!-- 9 --><ScalarVariable name="label" valueReference="8" causality="parameter" variability="fixed" initial="exact" description="free text">
      <String start="lag"/>
    </ScalarVariable>
    <!-- 10 --><ScalarVariable name="gain" valueReference="9" causality="parameter" variability="tunable" initial="exact" description="real gain">
      <Real start="1"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="6" dependencies="5"/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies="5"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
