//! Reading a scenario table: [`parse`] reads the CSV, checks the header against
//! [`COLUMNS`], and turns each row into a [`Scenario`] through [`Row`], which reads each cell
//! by its column's kind; the first problem stops reading with a [`ScenarioError`].

use std::collections::{BTreeMap, HashSet};
use std::path::Path;

use super::*;

/// Reads a scenario table. Lines starting with `#` are comments.
pub fn load(path: impl AsRef<Path>) -> Result<Vec<Scenario>, ScenarioError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    parse(&text, path)
}

/// Parses scenario-table text. `file` names the file in messages, and relative couch
/// paths resolve against its folder.
pub fn parse(text: &str, file: impl AsRef<Path>) -> Result<Vec<Scenario>, ScenarioError> {
    let file = file.as_ref();
    let mut reader = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let csv_error = |e: csv::Error| ScenarioError::Csv {
        file: file.to_path_buf(),
        line: e.position().map_or(1, |p| p.line()),
        message: e.to_string(),
    };
    let headers = reader.headers().map_err(csv_error)?.clone();
    if headers.is_empty() || headers.iter().all(str::is_empty) {
        return Err(ScenarioError::Empty {
            file: file.to_path_buf(),
        });
    }
    let mut seen = HashSet::new();
    for h in headers.iter() {
        if column(h).is_none() {
            return Err(ScenarioError::UnknownColumn {
                file: file.to_path_buf(),
                column: h.to_string(),
            });
        }
        if !seen.insert(h) {
            return Err(ScenarioError::DuplicateColumn {
                file: file.to_path_buf(),
                column: h.to_string(),
            });
        }
    }
    if let Some(missing) = COLUMNS
        .iter()
        .find(|c| c.default.is_none() && !seen.contains(c.name))
    {
        return Err(ScenarioError::MissingColumn {
            file: file.to_path_buf(),
            column: missing.name.to_string(),
        });
    }

    let base_dir = file.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut scenarios: Vec<Scenario> = Vec::new();
    for record in reader.records() {
        let record = record.map_err(csv_error)?;
        let line = record.position().map_or(0, |p| p.line());
        // serde does the record -> (column -> cell) step; the csv crate has already checked
        // that the row has as many cells as the header.
        let cells: BTreeMap<String, String> =
            record.deserialize(Some(&headers)).map_err(csv_error)?;
        let raw = headers
            .iter()
            .zip(record.iter())
            .map(|(h, v)| (h.to_string(), v.to_string()))
            .collect();
        let row = Row { file, line, cells };
        let scenario = row.scenario(&base_dir, raw)?;
        if scenarios.iter().any(|s| s.name == scenario.name) {
            return Err(row.error(
                "name",
                format!("a second scenario called `{}`", scenario.name),
            ));
        }
        scenarios.push(scenario);
    }
    if scenarios.is_empty() {
        return Err(ScenarioError::NoRows {
            file: file.to_path_buf(),
        });
    }
    Ok(scenarios)
}

struct Row<'a> {
    file: &'a Path,
    line: u64,
    cells: BTreeMap<String, String>,
}

impl Row<'_> {
    fn error(&self, column: &str, message: impl Into<String>) -> ScenarioError {
        ScenarioError::Value {
            file: self.file.to_path_buf(),
            line: self.line,
            column: column.to_string(),
            message: message.into(),
        }
    }

    /// The cell of `name`, or its default if the column is absent or the cell empty.
    fn cell(&self, name: &str) -> Result<&str, ScenarioError> {
        let col = column(name).expect("every column read is in COLUMNS");
        match (self.cells.get(name).map(String::as_str), col.default) {
            (Some(v), _) if !v.is_empty() => Ok(v),
            (_, Some(default)) => Ok(default),
            (_, None) => Err(self.error(name, "a value is required")),
        }
    }

    /// The column's kind, from [`COLUMNS`].
    fn kind(name: &str) -> Kind {
        column(name).expect("every column read is in COLUMNS").kind
    }

    /// A [`Kind::Count`]: an integer in `1..=max` (the documented limits [`MAX_TRIALS`],
    /// [`MAX_ITERATIONS`], [`MAX_FRACTIONS`]).
    fn count(&self, name: &str) -> Result<u32, ScenarioError> {
        let Kind::Count { max } = Self::kind(name) else {
            unreachable!("{name} is not a count")
        };
        let v = self.cell(name)?;
        match v.parse::<u64>() {
            Ok(n) if (1..=u64::from(max)).contains(&n) => Ok(n as u32),
            Ok(n) if n > u64::from(max) => Err(self.error(
                name,
                format!("`{v}` is above the limit {max} (see scenarios/README.md)"),
            )),
            _ => Err(self.error(name, format!("`{v}` is not an integer >= 1"))),
        }
    }

    /// A [`Kind::Number`] in SI: the cell, checked against its bound, times its factor.
    fn number(&self, name: &str) -> Result<f64, ScenarioError> {
        let Kind::Number { bound, .. } = Self::kind(name) else {
            unreachable!("{name} is not a number")
        };
        let v = self.cell(name)?;
        match Self::kind(name).si_value(v) {
            Some(Value::Real(x)) => Ok(x),
            _ => Err(self.error(
                name,
                format!(
                    "`{v}` is not {}",
                    match bound {
                        Bound::Positive => "a number > 0",
                        Bound::NonNegative => "a number >= 0",
                    }
                ),
            )),
        }
    }

    fn boolean(&self, name: &str) -> Result<bool, ScenarioError> {
        match (Self::kind(name), self.cell(name)?) {
            (Kind::Boolean, "true") => Ok(true),
            (Kind::Boolean, "false") => Ok(false),
            (_, v) => Err(self.error(name, format!("`{v}` is not true or false"))),
        }
    }

    /// A [`Kind::Choice`]: the index of the cell's word.
    fn choice(&self, name: &str) -> Result<usize, ScenarioError> {
        let Kind::Choice(words) = Self::kind(name) else {
            unreachable!("{name} is not a choice")
        };
        let v = self.cell(name)?;
        words.iter().position(|w| *w == v).ok_or_else(|| {
            let (last, first) = words.split_last().expect("a choice has words");
            self.error(name, format!("`{v}` is not {} or {last}", first.join(", ")))
        })
    }

    fn scenario(
        &self,
        base_dir: &Path,
        raw: Vec<(String, String)>,
    ) -> Result<Scenario, ScenarioError> {
        let name = self.name()?;
        let seed_s = self.cell("seed")?;
        let seed = seed_s.parse::<u64>().map_err(|_| {
            self.error("seed", format!("`{seed_s}` is not an integer 0 ..= 2^64-1"))
        })?;

        let rois = self.rois()?;

        let body_offset_sd = [
            self.number("offset_sd_rx_deg")?,
            self.number("offset_sd_ry_deg")?,
            self.number("offset_sd_rz_deg")?,
            self.number("offset_sd_tx_mm")?,
            self.number("offset_sd_ty_mm")?,
            self.number("offset_sd_tz_mm")?,
        ];

        let couch = self.couch(base_dir)?;
        let stop_rule = [StopRule::Fixed, StopRule::Aligned][self.choice("stop_rule")?];
        let fixation = self.fixation()?;

        let law = [ContactLaw::Point, ContactLaw::Stuck][self.choice("contact")?];
        let anatomy = Anatomy {
            cc_free: self.choice("placement")? == 1,
            thesis_back: self.choice("back")? == 1,
        };
        let surface = self.surface(base_dir)?;
        let contact = Contact {
            law,
            friction: self.number("friction_coefficient")?,
            stiffness_scale: self.number("tangential_stiffness_scale")?,
        };

        Ok(Scenario {
            name,
            description: self.cell("description")?.to_string(),
            seed,
            trials: self.count("trials")?,
            iterations: self.count("iterations")?,
            rois,
            body_offset_sd,
            force_correction: self.boolean("force_correction")?,
            observer: self.boolean("observer")?,
            parameter_estimation: self.boolean("parameter_estimation")?,
            measurement_noise: self.boolean("measurement_noise")?,
            force_noise_sd: self.number("force_noise_sd_N")?,
            f_min: self.number("f_min_N")?,
            f_max: self.number("f_max_N")?,
            couch,
            couch_error: self.boolean("couch_error")?,
            relief_valve: self.boolean("relief_valve")?,
            stop_rule,
            hold_when_aligned: self.boolean("hold_when_aligned")?,
            rotation_tolerance: self.number("align_tol_rot_deg")?,
            translation_tolerance: self.number("align_tol_trans_mm")?,
            fractions: self.count("fractions")?,
            patient: Patient {
                neck_length_scale: self.number("neck_length_scale")?,
                head_mass: self.number("head_mass_kg")?,
                head_mass_factor_per_10_fractions: self
                    .number("head_mass_factor_per_10_fractions")?,
            },
            fixation,
            contact,
            anatomy,
            surface,
            origin: Origin {
                file: self.file.to_path_buf(),
                line: self.line,
            },
            raw,
        })
    }

    /// The `name` cell, checked to be a folder name of the results.
    fn name(&self) -> Result<String, ScenarioError> {
        let name = self.cell("name")?.to_string();
        // The name is a folder of the results: no path separators, and not `.`, `..` or a
        // hidden folder (staging folders are hidden; `cradle merge` skips them).
        if !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
            || !name.starts_with(|c: char| c.is_ascii_alphanumeric())
        {
            return Err(self.error(
                "name",
                format!("`{name}` must start with a letter or digit and contain only letters, digits, `_`, `-` and `.`"),
            ));
        }
        Ok(name)
    }

    /// The `rois` cell: distinct ROIs joined by `+`, in cranial order.
    fn rois(&self) -> Result<Vec<Roi>, ScenarioError> {
        let rois_s = self.cell("rois")?;
        let mut rois = Vec::new();
        for part in rois_s.split('+').map(str::trim) {
            let roi = Roi::ALL
                .into_iter()
                .find(|r| r.as_str() == part)
                .ok_or_else(|| {
                    self.error(
                        "rois",
                        format!("`{part}` in `{rois_s}` is not one of body, c5, c2, skull"),
                    )
                })?;
            if rois.contains(&roi) {
                return Err(self.error("rois", format!("`{part}` appears twice in `{rois_s}`")));
            }
            rois.push(roi);
        }
        rois.sort();
        Ok(rois)
    }

    /// The `couch` cell: `default` or an FMU file relative to the table's folder.
    fn couch(&self, base_dir: &Path) -> Result<CouchVariant, ScenarioError> {
        Ok(match self.cell("couch")? {
            "default" => CouchVariant::Default,
            path if path.ends_with(".fmu") => {
                // Absolute, so that it means the same file wherever the .ssd is.
                let joined = base_dir.join(path);
                CouchVariant::Fmu(std::path::absolute(&joined).unwrap_or(joined))
            }
            other => {
                return Err(self.error(
                    "couch",
                    format!("`{other}` is neither `default` nor a path ending in .fmu"),
                ))
            }
        })
    }

    /// The fixation moment and its magnitude: both set or neither.
    fn fixation(&self) -> Result<Option<Fixation>, ScenarioError> {
        let moment = [
            None,
            Some(FixationMoment::Extension),
            Some(FixationMoment::LateralBending),
            Some(FixationMoment::AxialRotation),
        ][self.choice("fixation_moment")?];
        let magnitude = self.number("fixation_moment_Nm")?;
        Ok(match (moment, magnitude > 0.0) {
            (Some(moment), true) => Some(Fixation { moment, magnitude }),
            (None, false) => None,
            (Some(_), false) => {
                return Err(self.error(
                    "fixation_moment_Nm",
                    "must be > 0 when fixation_moment is set",
                ))
            }
            (None, true) => {
                return Err(self.error(
                    "fixation_moment_Nm",
                    "must be 0 when fixation_moment is none",
                ))
            }
        })
    }

    /// The contact surface file, if any, with its axes convention and SHA-256.
    fn surface(&self, base_dir: &Path) -> Result<Option<Surface>, ScenarioError> {
        let ras = self.choice("surface_axes")? == 1;
        Ok(match self.cell("surface")? {
            "" => None,
            path => {
                let joined = base_dir.join(path);
                let path = std::path::absolute(&joined).unwrap_or(joined);
                let sha256 = surface_sha256(&path).map_err(|e| self.error("surface", e))?;
                Some(Surface {
                    path,
                    ras,
                    sha256,
                    registration: None,
                })
            }
        })
    }
}
