//! The precomputed contact tables of the physical models: which file a `model` needs
//! ([`contact_of`]), read from the instance's resource folder ([`load_tables`]) and held by
//! reference ([`TableRef`]): a serialized state names them by file and fingerprint, and
//! deserializing takes the instance's tables again ([`TableRef::attach`]).

use super::*;

/// The precomputed tables a physical model uses, by reference: what a serialized state needs
/// to find the same tables again. The tables (about 120 kB) are shared only between an
/// instance and its FMU states (`Arc`) and are not serialized.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(from = "TableKey", into = "TableKey")]
pub(crate) struct TableRef {
    pub(crate) key: TableKey,
    /// `None` only after deserialization when no live instance had these tables.
    pub(crate) data: Option<Arc<MechanicsTables>>,
}

/// The serialized identity of a table file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct TableKey {
    /// The `model` parameter the tables serve (1 no-slip, 2 frictionless).
    pub(crate) model: i32,
    /// File name inside `resources/`.
    pub(crate) file: String,
    /// FNV-1a (64 bit) of the file's bytes.
    pub(crate) fingerprint: u64,
}

impl From<TableKey> for TableRef {
    /// Deserialization: the tables are attached afterwards, from the instance the state is
    /// deserialized into (`MembraneFmu::deserialized`).
    fn from(key: TableKey) -> Self {
        TableRef { key, data: None }
    }
}

impl From<TableRef> for TableKey {
    fn from(t: TableRef) -> Self {
        t.key
    }
}

/// FNV-1a, 64 bit: a fingerprint of a table file (not a security hash; it tells files apart).
pub(crate) fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Which contact model and table file a `model` value needs (`None`: geometric, no tables).
pub(crate) fn contact_of(model: i32) -> Result<Option<(Contact, &'static str)>, ModelError> {
    match model {
        0 => Ok(None),
        1 => Ok(Some((Contact::NoSlip, NO_SLIP_TABLES_BINARY))),
        2 => Ok(Some((Contact::Frictionless, FRICTIONLESS_TABLES_BINARY))),
        m => Err(param_error(
            "model",
            m,
            "must be 0 (geometric), 1 (physical, no-slip) or 2 (physical, frictionless)",
        )),
    }
}

/// Reads the precomputed tables for `model` from the FMU's resource folder (each instance its
/// own). Missing tables refuse initialization: solving the physical model directly would take
/// seconds per instance, and a silent switch to another model would change the results.
pub(crate) fn load_tables(
    resources: Option<&Path>,
    model: i32,
    contact: Contact,
    file: &str,
) -> Result<TableRef, ModelError> {
    let advice = "repackage the FMU with fmu-pack (it writes the tables into resources/), \
                  or set model = 0 (geometric), which needs no tables";
    let dir = resources.ok_or_else(|| {
        ModelError::Error(format!(
            "parameter model = {model} needs the table file resources/{file}, but the importer \
             gave no usable fmuResourceLocation; {advice}"
        ))
    })?;
    let path = dir.join(file);
    let refuse = |e: &dyn std::fmt::Display| {
        ModelError::Error(format!(
            "parameter model = {model} needs the table file {}: {e}; {advice}",
            path.display()
        ))
    };
    let bytes = std::fs::read(&path).map_err(|e| refuse(&e))?;
    let fingerprint = fnv1a(&bytes);
    let tables = Arc::new(table_file::read_tables_binary(&bytes).map_err(|e| refuse(&e))?);
    if tables.contact.contact != contact {
        return Err(ModelError::Error(format!(
            "{}: holds {:?} contact tables, model = {model} needs {contact:?}; {advice}",
            path.display(),
            tables.contact.contact
        )));
    }
    Ok(TableRef {
        key: TableKey {
            model,
            file: file.to_owned(),
            fingerprint,
        },
        data: Some(tables),
    })
}

impl TableRef {
    /// The tables, attached after deserialization if need be: from `instance` (the tables of
    /// the instance the state goes into) if they have the recorded fingerprint, else read from
    /// `resources` (that instance's folder), whose file must have that fingerprint.
    pub(crate) fn attach(
        &mut self,
        instance: Option<&TableRef>,
        resources: Option<&Path>,
    ) -> Result<Arc<MechanicsTables>, ModelError> {
        if let Some(t) = &self.data {
            return Ok(t.clone());
        }
        let k = &self.key;
        if let Some(t) = instance
            .filter(|i| i.key.fingerprint == k.fingerprint)
            .and_then(|i| i.data.clone())
        {
            self.data = Some(t.clone());
            return Ok(t);
        }
        let missing = |why: String| {
            ModelError::Error(format!(
                "the FMU state uses the tables resources/{} (model = {}, fingerprint {:016x}), \
                 which this instance does not hold and {why}; restore the state into an \
                 instance of the same Membrane.fmu",
                k.file, k.model, k.fingerprint
            ))
        };
        let dir = resources.ok_or_else(|| missing("it has no resource folder".into()))?;
        let path = dir.join(&k.file);
        let bytes = std::fs::read(&path)
            .map_err(|e| missing(format!("{} cannot be read ({e})", path.display())))?;
        if fnv1a(&bytes) != k.fingerprint {
            return Err(missing(format!(
                "{} has another fingerprint ({:016x})",
                path.display(),
                fnv1a(&bytes)
            )));
        }
        let t = Arc::new(
            table_file::read_tables_binary(&bytes)
                .map_err(|e| missing(format!("{} does not parse ({e})", path.display())))?,
        );
        self.data = Some(t.clone());
        Ok(t)
    }
}
