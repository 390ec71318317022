<?xml version="1.0" encoding="UTF-8"?>
<fmiBuildDescription fmiVersion="3.0">
  <BuildConfiguration modelIdentifier="FossenVehicle">
    <SourceFileSet language="C99">
      <SourceFile name="model.c"/>
      <SourceFile name="cosimulation.c"/>
      <SourceFile name="fmi3Functions.c"/>
    </SourceFileSet>
  </BuildConfiguration>
</fmiBuildDescription>
