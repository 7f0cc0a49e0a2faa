//! `Membrane.fmu`'s shared library: the FMI 2.0 Co-Simulation entry points for
//! [`membrane_fmu::MembraneFmu`]. The face crate exports nothing itself, so that `Plant.fmu`
//! (`fmus/plant`) can link the same model without a second set of `fmi2*` symbols.

fmu_runtime::export_fmu!(membrane_fmu::MembraneFmu);
