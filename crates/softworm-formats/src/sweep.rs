//! The model sweep CSV (section 3 of the formats README).
//!
//! The first four columns are fixed by the format:
//! `pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m`. This writer follows them
//! with the rest of the model's [`Response`] in file units, one stretch/tension pair per
//! fiber family, a stability margin and a `status`, and then any trailing columns the
//! caller declares (e.g. `alpha_deg` when one file holds sweeps of several actuators).
//! Leading extra columns are not possible by construction.
//!
//! Numbers are written in Rust's shortest form that reads back to the same `f64`, so the
//! file loses nothing; non-finite numbers and the outputs of a pressure without a stable
//! equilibrium are empty cells.
//!
//! ```
//! use softworm_formats::sweep::SweepCsvWriter;
//! use softworm_model::{Actuator, ActuatorParams, Geometry, Numerics};
//! let params = ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[-3.0]);
//! let actuator = Actuator::new(params, Numerics::default())?;
//! let pressures_pa = [0.0, 30e3, 60e3];
//! let results = actuator.sweep(&pressures_pa);
//! let mut csv = SweepCsvWriter::new(Vec::new(), 1)?;
//! csv.write_sweep(&pressures_pa, &results, &[])?;
//! let text = String::from_utf8(csv.into_inner()?)?;
//! let records = softworm_formats::read_sweep_csv(&text)?;
//! assert_eq!(records.len(), 3);
//! assert!(records[2].axial_stretch.unwrap() > 1.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use softworm_model::{Instability, MAX_FIBER_FAMILIES, Response, SolveError};
use std::fmt;
use std::io::{self, Write};
use std::str::FromStr;

/// The format's fixed first columns, in order.
pub const FIXED_COLUMNS: [&str; 4] = [
    "pressure_kpa",
    "axial_stretch",
    "radial_stretch",
    "twist_rad_per_m",
];

/// Columns after the fixed ones and before the fiber columns.
const RESPONSE_COLUMNS: [&str; 8] = [
    "outer_diameter_mm",
    "twist_angle_deg",
    "length_mm",
    "cavity_volume_mm3",
    "compliance_mm3_per_kpa",
    "d_axial_stretch_per_kpa",
    "d_radial_stretch_per_kpa",
    "d_twist_rad_per_m_per_kpa",
];

/// Columns after the fiber columns.
const TAIL_COLUMNS: [&str; 5] = [
    "contact_pressure_kpa",
    "contact_length_mm",
    "contact_force_n",
    "stability_margin",
    "status",
];

/// The standard header for `fiber_count` fiber families, without caller columns.
pub fn sweep_columns(fiber_count: usize) -> Vec<String> {
    let mut out: Vec<String> = FIXED_COLUMNS
        .iter()
        .chain(&RESPONSE_COLUMNS)
        .map(|s| s.to_string())
        .collect();
    for i in 1..=fiber_count {
        out.push(format!("fiber{i}_stretch"));
        out.push(format!("fiber{i}_tension_n"));
    }
    out.extend(TAIL_COLUMNS.iter().map(|s| s.to_string()));
    out
}

/// What became of one pressure of a sweep (the `status` column).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SweepStatus {
    /// A stable equilibrium; all output cells are filled.
    Stable,
    /// Above a limit point of the loading path: no stable equilibrium nearby.
    LimitPoint,
    /// Above the pressure where inflation runs away.
    RunAway,
    /// The solver failed for another reason.
    Failed,
}

impl SweepStatus {
    /// Every status, in the order of the enum.
    pub const ALL: [SweepStatus; 4] = [Self::Stable, Self::LimitPoint, Self::RunAway, Self::Failed];

    /// The text written in the `status` column.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Stable => "stable",
            Self::LimitPoint => "limit-point",
            Self::RunAway => "run-away",
            Self::Failed => "failed",
        }
    }

    /// The status of one solve.
    pub fn of(result: &Result<Response, SolveError>) -> Self {
        match result {
            Ok(_) => Self::Stable,
            Err(SolveError::Unstable {
                kind: Instability::LimitPoint,
                ..
            }) => Self::LimitPoint,
            Err(SolveError::Unstable {
                kind: Instability::RunAway,
                ..
            }) => Self::RunAway,
            Err(_) => Self::Failed,
        }
    }
}

impl fmt::Display for SweepStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for SweepStatus {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|st| st.as_str() == s)
            .ok_or_else(|| {
                let known: Vec<&str> = Self::ALL.iter().map(|st| st.as_str()).collect();
                format!("unknown status {s:?} (known: {})", known.join(", "))
            })
    }
}

/// Why a sweep CSV could not be written or read. Every message is one line.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepCsvError {
    /// The underlying writer failed.
    #[error("cannot write sweep CSV: {0}")]
    Io(#[from] io::Error),
    /// A caller column name that would break the file or clash with a standard column.
    #[error("invalid extra column name {name:?}: {reason}")]
    InvalidColumnName {
        /// The name given.
        name: String,
        /// Why it is refused.
        reason: &'static str,
    },
    /// More fiber families than a [`Response`] carries.
    #[error("at most {max} fiber families fit in a sweep CSV, got {count}", max = MAX_FIBER_FAMILIES)]
    TooManyFibers {
        /// Number asked for.
        count: usize,
    },
    /// A row with a different number of caller values than declared columns.
    #[error("expected {expected} extra column values, got {got}")]
    ExtraValueCount {
        /// Declared extra columns.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// Pressures and results of different lengths.
    #[error("{pressures} pressures but {results} results")]
    LengthMismatch {
        /// Number of pressures.
        pressures: usize,
        /// Number of results.
        results: usize,
    },
    /// Reading: nothing at all, not even a header.
    #[error("empty sweep CSV: no header line")]
    Empty,
    /// Reading: the header does not start with the fixed columns.
    #[error("header must start with {}, got {found:?}", FIXED_COLUMNS.join(","))]
    Header {
        /// The header line found (possibly shortened).
        found: String,
    },
    /// Reading: a row with the wrong number of cells.
    #[error("row {row} (line {line}): expected {expected} cells as in the header, got {got}")]
    CellCount {
        /// Data row, from 1.
        row: usize,
        /// Line in the file, from 1 (the header is line 1).
        line: usize,
        /// Cells in the header.
        expected: usize,
        /// Cells in this row.
        got: usize,
    },
    /// Reading: a cell that cannot be read.
    #[error("row {row} (line {line}), column {column}: {problem}")]
    Cell {
        /// Data row, from 1.
        row: usize,
        /// Line in the file, from 1 (the header is line 1).
        line: usize,
        /// Column name.
        column: &'static str,
        /// What is wrong, with the cell's text.
        problem: String,
    },
}

/// Writes a sweep CSV: the header on creation, then one row per pressure.
#[derive(Debug)]
pub struct SweepCsvWriter<W: Write> {
    out: W,
    fiber_count: usize,
    extra_columns: usize,
}

impl<W: Write> SweepCsvWriter<W> {
    /// Starts a file with the standard columns for `fiber_count` families.
    pub fn new(out: W, fiber_count: usize) -> Result<Self, SweepCsvError> {
        Self::with_extra_columns(out, fiber_count, &[])
    }

    /// Starts a file with the standard columns followed by `extra_columns` (names made of
    /// ASCII letters, digits and `_`, distinct from each other and from the standard
    /// ones). Each row then takes one number per extra column.
    pub fn with_extra_columns(
        mut out: W,
        fiber_count: usize,
        extra_columns: &[&str],
    ) -> Result<Self, SweepCsvError> {
        if fiber_count > MAX_FIBER_FAMILIES {
            return Err(SweepCsvError::TooManyFibers { count: fiber_count });
        }
        let mut header = sweep_columns(fiber_count);
        for (i, name) in extra_columns.iter().enumerate() {
            let invalid = |reason| SweepCsvError::InvalidColumnName {
                name: (*name).to_owned(),
                reason,
            };
            if name.is_empty() {
                return Err(invalid("empty"));
            }
            if !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(invalid("use only ASCII letters, digits and '_'"));
            }
            if header.iter().any(|h| h == name) || extra_columns[..i].contains(name) {
                return Err(invalid("duplicate column"));
            }
            header.push((*name).to_owned());
        }
        writeln!(out, "{}", header.join(","))?;
        Ok(Self {
            out,
            fiber_count,
            extra_columns: extra_columns.len(),
        })
    }

    /// Writes the row for one pressure (Pa) and its result, followed by one value per
    /// extra column. The pressure is taken from the caller, not from the result, so that
    /// every row (stable or not) carries the pressure that was asked for.
    pub fn write_row(
        &mut self,
        pressure_pa: f64,
        result: &Result<Response, SolveError>,
        extra: &[f64],
    ) -> Result<(), SweepCsvError> {
        if extra.len() != self.extra_columns {
            return Err(SweepCsvError::ExtraValueCount {
                expected: self.extra_columns,
                got: extra.len(),
            });
        }
        let mut cells: Vec<String> = Vec::with_capacity(17 + 2 * self.fiber_count + extra.len());
        cells.push(number(pressure_pa / 1e3));
        let outputs = 3 + RESPONSE_COLUMNS.len() + 2 * self.fiber_count + TAIL_COLUMNS.len() - 1;
        match result {
            Ok(r) => {
                let d = &r.d_dp;
                cells.extend(
                    [
                        r.axial_stretch,
                        r.radial_stretch,
                        r.twist_rad_per_m,
                        r.outer_diameter_m * 1e3,
                        r.twist_angle_rad.to_degrees(),
                        r.length_m * 1e3,
                        r.cavity_volume_m3 * 1e9,
                        // m^3/Pa -> mm^3/kPa, and 1/Pa -> 1/kPa below.
                        d.cavity_volume_m3 * 1e12,
                        d.axial_stretch * 1e3,
                        d.radial_stretch * 1e3,
                        d.twist_rad_per_m * 1e3,
                    ]
                    .map(number),
                );
                for i in 0..self.fiber_count {
                    if i < r.fiber_count {
                        cells.push(number(r.fiber_stretch[i]));
                        cells.push(number(r.fiber_tension_n[i]));
                    } else {
                        cells.extend([String::new(), String::new()]);
                    }
                }
                cells.extend(
                    [
                        r.contact_pressure_pa / 1e3,
                        r.contact_length_m * 1e3,
                        r.contact_normal_force_n,
                        r.stability_margin,
                    ]
                    .map(number),
                );
            }
            Err(_) => cells.extend(std::iter::repeat_n(String::new(), outputs)),
        }
        cells.push(SweepStatus::of(result).as_str().to_owned());
        cells.extend(extra.iter().map(|&v| number(v)));
        writeln!(self.out, "{}", cells.join(","))?;
        Ok(())
    }

    /// Writes one row per pressure, all with the same extra values (e.g. the fiber angle
    /// of this actuator when several share one file).
    pub fn write_sweep(
        &mut self,
        pressures_pa: &[f64],
        results: &[Result<Response, SolveError>],
        extra: &[f64],
    ) -> Result<(), SweepCsvError> {
        if pressures_pa.len() != results.len() {
            return Err(SweepCsvError::LengthMismatch {
                pressures: pressures_pa.len(),
                results: results.len(),
            });
        }
        for (p, r) in pressures_pa.iter().zip(results) {
            self.write_row(*p, r, extra)?;
        }
        Ok(())
    }

    /// Flushes and hands back the writer.
    pub fn into_inner(mut self) -> Result<W, SweepCsvError> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// A number in a cell: shortest round-trip form; exponent form for very small or large
/// magnitudes (a twist of 1e-17 rad/m would otherwise take 20 digits); empty if not
/// finite.
fn number(x: f64) -> String {
    if x.is_finite() {
        crate::actuator::num(x)
    } else {
        String::new()
    }
}

/// The fixed columns and status of one row of a sweep CSV.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepRecord {
    /// Gauge pressure (kPa); always present.
    pub pressure_kpa: f64,
    /// `l / L`; `None` for an empty cell (no stable equilibrium).
    pub axial_stretch: Option<f64>,
    /// `b / B`; `None` for an empty cell.
    pub radial_stretch: Option<f64>,
    /// Twist per deformed length (rad/m); `None` for an empty cell.
    pub twist_rad_per_m: Option<f64>,
    /// The `status` column; `None` if the file has no such column or the cell is empty.
    pub status: Option<SweepStatus>,
}

/// Reads the fixed columns and `status` of a sweep CSV (any other columns are skipped).
///
/// Cells are not quoted in this format; a row must have as many cells as the header.
pub fn read_sweep_csv(text: &str) -> Result<Vec<SweepRecord>, SweepCsvError> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)));
    let (_, header) = lines.next().ok_or(SweepCsvError::Empty)?;
    let names: Vec<&str> = header.split(',').collect();
    if names.len() < FIXED_COLUMNS.len() || names[..FIXED_COLUMNS.len()] != FIXED_COLUMNS {
        let found: String = header.chars().take(200).collect();
        return Err(SweepCsvError::Header { found });
    }
    let status_col = names.iter().position(|n| *n == "status");
    let mut out = Vec::new();
    let mut row = 0;
    for (line, text) in lines {
        if text.trim().is_empty() {
            continue;
        }
        row += 1;
        let cells: Vec<&str> = text.split(',').collect();
        if cells.len() != names.len() {
            return Err(SweepCsvError::CellCount {
                row,
                line,
                expected: names.len(),
                got: cells.len(),
            });
        }
        let cell_error = |column: &'static str, problem: String| SweepCsvError::Cell {
            row,
            line,
            column,
            problem,
        };
        let optional = |i: usize| -> Result<Option<f64>, SweepCsvError> {
            let cell = cells[i].trim();
            if cell.is_empty() {
                return Ok(None);
            }
            match cell.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(Some(v)),
                _ => Err(cell_error(
                    FIXED_COLUMNS[i],
                    format!("not a finite number: {:?}", short(cell)),
                )),
            }
        };
        let pressure_kpa = optional(0)?.ok_or_else(|| {
            cell_error(
                FIXED_COLUMNS[0],
                "is empty; every row needs a pressure".into(),
            )
        })?;
        let status = match status_col.map(|i| cells[i].trim()) {
            None | Some("") => None,
            Some(s) => Some(
                s.parse::<SweepStatus>()
                    .map_err(|e| cell_error("status", e))?,
            ),
        };
        out.push(SweepRecord {
            pressure_kpa,
            axial_stretch: optional(1)?,
            radial_stretch: optional(2)?,
            twist_rad_per_m: optional(3)?,
            status,
        });
    }
    Ok(out)
}

/// A cell's text for a message, cut so a huge cell does not flood the terminal.
fn short(cell: &str) -> String {
    cell.chars().take(40).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use softworm_model::{Actuator, ActuatorParams, Geometry, Numerics};

    fn paper(angles: &[f64]) -> Actuator {
        Actuator::new(
            ActuatorParams::with_kevlar(Geometry::paper_characterisation(), angles),
            Numerics::default(),
        )
        .unwrap()
    }

    fn write(
        actuator: &Actuator,
        pressures_pa: &[f64],
        extra_cols: &[&str],
        extra: &[f64],
    ) -> String {
        let results = actuator.sweep(pressures_pa);
        let mut w = SweepCsvWriter::with_extra_columns(
            Vec::new(),
            actuator.params().fibers.len(),
            extra_cols,
        )
        .unwrap();
        w.write_sweep(pressures_pa, &results, extra).unwrap();
        String::from_utf8(w.into_inner().unwrap()).unwrap()
    }

    #[test]
    fn header_is_exact() {
        let text = write(&paper(&[3.0, -3.0]), &[0.0], &["alpha_deg"], &[3.0]);
        let header = text.lines().next().unwrap();
        assert_eq!(
            header,
            "pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m,outer_diameter_mm,\
             twist_angle_deg,length_mm,cavity_volume_mm3,compliance_mm3_per_kpa,\
             d_axial_stretch_per_kpa,d_radial_stretch_per_kpa,d_twist_rad_per_m_per_kpa,\
             fiber1_stretch,fiber1_tension_n,fiber2_stretch,fiber2_tension_n,\
             contact_pressure_kpa,contact_length_mm,contact_force_n,stability_margin,status,alpha_deg"
        );
        for line in text.lines() {
            assert_eq!(line.split(',').count(), header.split(',').count(), "{line}");
        }
    }

    #[test]
    fn stable_rows_carry_the_response_exactly() {
        let act = paper(&[-3.0]);
        let pressures = [0.0, 31e3, 62e3];
        let text = write(&act, &pressures, &[], &[]);
        let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        let results = act.sweep(&pressures);
        for (line, result) in text.lines().skip(1).zip(&results) {
            let r = result.as_ref().unwrap();
            let cells: Vec<&str> = line.split(',').collect();
            let get = |name: &str| -> f64 {
                cells[header.iter().position(|h| *h == name).unwrap()]
                    .parse()
                    .unwrap()
            };
            // Shortest round-trip form: bit-identical after reading back.
            assert_eq!(get("axial_stretch"), r.axial_stretch);
            assert_eq!(get("radial_stretch"), r.radial_stretch);
            assert_eq!(get("twist_rad_per_m"), r.twist_rad_per_m);
            assert_eq!(get("fiber1_stretch"), r.fiber_stretch[0]);
            assert_eq!(get("stability_margin"), r.stability_margin);
            assert!((get("outer_diameter_mm") - r.outer_diameter_m * 1e3).abs() < 1e-12);
            assert!((get("cavity_volume_mm3") - r.cavity_volume_m3 * 1e9).abs() < 1e-6);
            assert!((get("compliance_mm3_per_kpa") - r.d_dp.cavity_volume_m3 * 1e12).abs() < 1e-9);
            assert_eq!(cells.last().copied(), Some("stable"));
        }
        let records = read_sweep_csv(&text).unwrap();
        assert_eq!(records.len(), 3);
        assert_eq!(records[1].pressure_kpa, 31.0);
        assert_eq!(
            records[2].axial_stretch,
            Some(results[2].as_ref().unwrap().axial_stretch)
        );
        assert!(
            records
                .iter()
                .all(|r| r.status == Some(SweepStatus::Stable))
        );
    }

    #[test]
    fn unstable_rows_keep_only_the_pressure() {
        // Axial fibers: the path has a limit point in the 60s of kPa.
        let act = paper(&[90.0]);
        let text = write(&act, &[0.0, 40e3, 80e3], &["alpha_deg"], &[90.0]);
        let last: Vec<&str> = text.lines().last().unwrap().split(',').collect();
        assert_eq!(last[0], "80");
        assert!(
            last[1..last.len() - 2].iter().all(|c| c.is_empty()),
            "{last:?}"
        );
        assert_eq!(last[last.len() - 2], "limit-point");
        assert_eq!(last[last.len() - 1], "90");
        let records = read_sweep_csv(&text).unwrap();
        assert_eq!(records[2].status, Some(SweepStatus::LimitPoint));
        assert_eq!(records[2].axial_stretch, None);
        assert_eq!(records[1].status, Some(SweepStatus::Stable));
    }

    #[test]
    fn status_of_each_error() {
        let unstable = |kind| SolveError::Unstable {
            kind,
            last_stable_pressure_pa: 1.0,
            requested_pa: 2.0,
        };
        assert_eq!(
            SweepStatus::of(&Err(unstable(Instability::LimitPoint))),
            SweepStatus::LimitPoint
        );
        assert_eq!(
            SweepStatus::of(&Err(unstable(Instability::RunAway))),
            SweepStatus::RunAway
        );
        assert_eq!(
            SweepStatus::of(&Err(SolveError::NotConverged { pressure_pa: 1.0 })),
            SweepStatus::Failed
        );
        assert_eq!(
            SweepStatus::of(&Err(SolveError::InvalidPressure(-1.0))),
            SweepStatus::Failed
        );
        for s in SweepStatus::ALL {
            assert_eq!(s.as_str().parse::<SweepStatus>(), Ok(s));
        }
    }

    #[test]
    fn writer_rejects_bad_use() {
        let bad = |cols: &[&str]| {
            SweepCsvWriter::with_extra_columns(Vec::new(), 1, cols)
                .unwrap_err()
                .to_string()
        };
        assert!(bad(&["a,b"]).contains("ASCII"));
        assert!(bad(&[""]).contains("empty"));
        assert!(bad(&["status"]).contains("duplicate"));
        assert!(bad(&["x", "x"]).contains("duplicate"));
        assert!(SweepCsvWriter::new(Vec::new(), 5).is_err());
        let mut w = SweepCsvWriter::with_extra_columns(Vec::new(), 1, &["alpha_deg"]).unwrap();
        let e = w
            .write_row(0.0, &Err(SolveError::InvalidPressure(-1.0)), &[])
            .unwrap_err();
        assert_eq!(e.to_string(), "expected 1 extra column values, got 0");
        let e = w.write_sweep(&[0.0, 1.0], &[], &[1.0]).unwrap_err();
        assert_eq!(e.to_string(), "2 pressures but 0 results");
    }

    #[test]
    fn reader_errors_name_row_and_column() {
        let head = "pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m,status\n";
        let cases = [
            ("", "empty sweep CSV: no header line".to_owned()),
            (
                "axial_stretch,pressure_kpa\n",
                "header must start with pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m, got \"axial_stretch,pressure_kpa\"".to_owned(),
            ),
            (&*format!("{head}0,1,1,0,stable\n1,abc,1,0,stable\n"), "row 2 (line 3), column axial_stretch: not a finite number: \"abc\"".to_owned()),
            (&*format!("{head}0,1,1,NaN,stable\n"), "row 1 (line 2), column twist_rad_per_m: not a finite number: \"NaN\"".to_owned()),
            (&*format!("{head},1,1,0,stable\n"), "row 1 (line 2), column pressure_kpa: is empty; every row needs a pressure".to_owned()),
            (&*format!("{head}0,1,1,0\n"), "row 1 (line 2): expected 5 cells as in the header, got 4".to_owned()),
            (
                &*format!("{head}0,1,1,0,wobbly\n"),
                "row 1 (line 2), column status: unknown status \"wobbly\" (known: stable, limit-point, run-away, failed)".to_owned(),
            ),
        ];
        for (text, expected) in cases {
            let e = read_sweep_csv(text).unwrap_err().to_string();
            assert_eq!(e, expected);
            assert!(!e.contains('\n'));
        }
    }

    #[test]
    fn reader_takes_four_column_files_and_crlf() {
        let text =
            "pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m\r\n1.5,1.01,,-2\r\n\r\n";
        let r = read_sweep_csv(text).unwrap();
        assert_eq!(
            r,
            vec![SweepRecord {
                pressure_kpa: 1.5,
                axial_stretch: Some(1.01),
                radial_stretch: None,
                twist_rad_per_m: Some(-2.0),
                status: None
            }]
        );
    }

    #[test]
    fn numbers_round_trip() {
        for x in [
            0.0,
            -0.0,
            1.0,
            6.894444444444445,
            1e-17,
            -3.2e-9,
            1.234e20,
            5e-324,
            f64::MAX,
        ] {
            let s = number(x);
            assert_eq!(s.parse::<f64>().unwrap(), x, "{s}");
            assert!(s.len() < 30, "{s}");
        }
        assert_eq!(number(f64::NAN), "");
        assert_eq!(number(f64::INFINITY), "");
    }
}
