//! The membrane tables every trial shares ([`Models`]), read from the packed FMUs or
//! generated, and the patients built on them.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use controller::Settings;
use membrane::{table_file, Contact, MechanicsTables, TableSpec};
use patient::{MembraneModel, Membranes, Parameters, Patient};

use super::{Failure, Variant, NO_SLIP_TABLES};

/// What every trial shares: the membrane tables of the plant and of the nominal model.
#[derive(Debug, Clone)]
pub struct Models {
    /// No-slip tables of the plant's membranes (`Membrane.fmu`'s resources).
    pub plant_tables: Arc<MechanicsTables>,
    /// No-slip tables of the controller's nominal model (`Controller.fmu`'s resources).
    pub nominal_tables: Arc<MechanicsTables>,
    pub variant: Variant,
    /// Applied to the controller's settings after the FMU defaults and the scenario's
    /// bindings, for diagnosis (e.g. the step check off); `None` (the co-simulation) leaves
    /// them.
    pub controller_settings: Option<fn(&mut Settings)>,
    /// For diagnosis: the controller's force model (`NominalModel::forces_at`, its contacts)
    /// at the plant's true body offset instead of the body offset the controller linearises
    /// at, its estimate (what `Controller.fmu` does; `false`, the co-simulation).
    pub force_model_at_true_body: bool,
    /// Patients already built, per tables (by address) and back of the head:
    /// `Patient::new` builds the back's ray-cast hierarchy (about 28 ms with the thesis'
    /// back), and a trial starts from a copy (`Patient::with_parameters`: the same patient as
    /// `Patient::new` with those parameters; a pure function of its inputs, so sharing it
    /// changes no result).
    /// Per tables (address), back of the head and surface file (path, RAS axes).
    #[allow(clippy::type_complexity)]
    prototypes: Arc<Mutex<Vec<(usize, patient::BackShape, Option<(PathBuf, bool)>, Patient)>>>,
}

impl Models {
    /// The patient with `parameters` on the membranes of `tables` (the plant's or the
    /// nominal model's), on the patient's own `surface` if given (the plant), from a
    /// prototype per tables, back of the head and surface.
    pub(super) fn patient(
        &self,
        tables: &Arc<MechanicsTables>,
        parameters: Parameters,
        surface: Option<&master::scenario::Surface>,
    ) -> Result<Patient, String> {
        let key = Arc::as_ptr(tables) as usize;
        let own = surface.map(|f| (f.path.clone(), f.ras));
        let proto = {
            let mut cache = self
                .prototypes
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            match cache
                .iter()
                .find(|(k, b, f, _)| *k == key && *b == parameters.back && *f == own)
            {
                Some((_, _, _, p)) => p.clone(),
                None => {
                    let membranes = Membranes::table_5_7(&MembraneModel::Physical(tables.clone()))
                        .map_err(|e| format!("membranes: {e}"))?;
                    let p = Patient::new(
                        membranes,
                        Parameters {
                            back: parameters.back,
                            ..Parameters::default()
                        },
                    )
                    .map_err(|e| e.to_string())?;
                    let p = match surface {
                        Some(f) => p.with_surface(crate::surface::mesh(f)?),
                        None => p,
                    };
                    cache.push((key, parameters.back, own, p.clone()));
                    p
                }
            }
        };
        proto.with_parameters(parameters).map_err(|e| e.to_string())
    }

    /// Both models on the same tables.
    pub fn new(tables: Arc<MechanicsTables>) -> Models {
        Models::on(tables.clone(), tables)
    }

    /// The plant's and the nominal model's tables, as the co-simulation runs them.
    fn on(plant_tables: Arc<MechanicsTables>, nominal_tables: Arc<MechanicsTables>) -> Models {
        Models {
            plant_tables,
            nominal_tables,
            variant: Variant::default(),
            controller_settings: None,
            force_model_at_true_body: false,
            prototypes: Arc::default(),
        }
    }

    /// The tables generated on the membrane crate's default grid, as `fmu-pack` writes them
    /// into the FMUs' resources (a few seconds).
    pub fn generate() -> Result<Models, Failure> {
        let t = MechanicsTables::generate(Contact::NoSlip, &TableSpec::default())
            .map_err(|e| Failure::Tables(e.to_string()))?;
        Ok(Models::new(Arc::new(t)))
    }

    /// The plant's tables from a packed `Membrane.fmu`, the nominal model's from a packed
    /// `Controller.fmu`: exactly what the co-simulated system uses.
    pub fn from_fmus(membrane_fmu: &Path, controller_fmu: &Path) -> Result<Models, Failure> {
        Ok(Models::on(
            Arc::new(tables_in_fmu(membrane_fmu)?),
            Arc::new(tables_in_fmu(controller_fmu)?),
        ))
    }
}

/// The bytes of `resources/membrane-noslip.tables` inside a packed FMU.
pub fn table_bytes_in_fmu(fmu: &Path) -> Result<Vec<u8>, Failure> {
    let err = |e: &dyn std::fmt::Display| Failure::Tables(format!("{}: {e}", fmu.display()));
    let file = std::fs::File::open(fmu).map_err(|e| err(&e))?;
    let mut zip = zip::ZipArchive::new(file).map_err(|e| err(&e))?;
    let mut entry = zip
        .by_name(&format!("resources/{NO_SLIP_TABLES}"))
        .map_err(|e| err(&e))?;
    let mut bytes = Vec::new();
    entry.read_to_end(&mut bytes).map_err(|e| err(&e))?;
    Ok(bytes)
}

/// The membranes' no-slip tables packed in an FMU ([`table_bytes_in_fmu`]).
pub fn tables_in_fmu(fmu: &Path) -> Result<MechanicsTables, Failure> {
    let bytes = table_bytes_in_fmu(fmu)?;
    table_file::read_tables(&bytes[..])
        .map_err(|e| Failure::Tables(format!("{}: {e}", fmu.display())))
}
