//! Rig data (format section 2): a folder with `actuator.toml` and `samples.csv`.
//!
//! `samples.csv` starts with the header
//! `time_s,pressure_cmd_kpa,pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m`
//! exactly; further columns may follow (the formats' general rule) and are reported, not
//! read. `time_s` must increase from row to row and `pressure_cmd_kpa` be present in every
//! row; an empty `axial_stretch`, `radial_stretch` or `twist_rad_per_m` cell means "not
//! measured at this sample". An empty `pressure_kpa` is read the same way (a sensor that
//! gave nothing), so a calibration can see the gap instead of the file being refused.
//!
//! Values come out in SI (Pa); stretches and twist are as in the file. The folder declares
//! only the nominal actuator: whatever else is in the data is for the calibration to find.

use crate::actuator::{ActuatorError, ParsedActuator, parse_actuator};
use std::io::{self, Write};

/// The columns `samples.csv` starts with, in order.
pub const SAMPLE_COLUMNS: [&str; 6] = [
    "time_s",
    "pressure_cmd_kpa",
    "pressure_kpa",
    "axial_stretch",
    "radial_stretch",
    "twist_rad_per_m",
];

/// One row of `samples.csv`, in SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigSample {
    /// Seconds since the start of the run.
    pub time_s: f64,
    /// The pressure the regulator was commanded to (Pa, gauge).
    pub pressure_cmd_pa: f64,
    /// Gauge pressure measured at the manifold, upstream of the supply line (Pa); `None`
    /// for an empty cell.
    pub pressure_pa: Option<f64>,
    /// `l / L` over the middle two-thirds; `None` when not measured.
    pub axial_stretch: Option<f64>,
    /// `b / B` of the outer surface; `None` when not measured.
    pub radial_stretch: Option<f64>,
    /// Twist per deformed length (rad/m); `None` when not measured.
    pub twist_rad_per_m: Option<f64>,
}

/// A rig-data folder, read.
#[derive(Clone, Debug)]
pub struct RigData {
    /// The declared (nominal) actuator.
    pub actuator: ParsedActuator,
    /// The samples, in file order (time increasing).
    pub samples: Vec<RigSample>,
    /// Columns after the standard six, which were skipped.
    pub extra_columns: Vec<String>,
}

/// Why rig data could not be read or written. Every message is one line and names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RigDataError {
    /// `actuator.toml` is not a valid actuator description.
    #[error("actuator.toml: {0}")]
    Actuator(#[from] ActuatorError),
    /// The writer failed.
    #[error("cannot write samples.csv: {0}")]
    Io(#[from] io::Error),
    /// Nothing at all, not even a header.
    #[error("samples.csv is empty: it needs the header {}", SAMPLE_COLUMNS.join(","))]
    Empty,
    /// The header does not start with the six columns.
    #[error("samples.csv: the header must start with {}, got {found:?}", SAMPLE_COLUMNS.join(","))]
    Header {
        /// The header found (shortened).
        found: String,
    },
    /// A header with no data rows.
    #[error("samples.csv has a header but no samples")]
    NoSamples,
    /// A row with a different number of cells than the header.
    #[error("samples.csv line {line}: expected {expected} cells as in the header, got {got}")]
    CellCount {
        /// Line in the file, from 1 (the header is line 1).
        line: usize,
        /// Cells in the header.
        expected: usize,
        /// Cells in this row.
        got: usize,
    },
    /// A cell that cannot be read.
    #[error("samples.csv line {line}, column {column}: {problem}")]
    Cell {
        /// Line in the file, from 1.
        line: usize,
        /// Column name.
        column: &'static str,
        /// What is wrong, with the cell's text.
        problem: String,
    },
    /// A sample that cannot be written (the reader would refuse it).
    #[error("cannot write samples.csv: {column} {problem}")]
    NotWritable {
        /// Column name.
        column: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// More rows than [`crate::limits::MAX_RIG_SAMPLES`].
    #[error(
        "samples.csv has more than {limit} samples (the limit); split the recording or decimate it"
    )]
    TooManySamples {
        /// The limit.
        limit: usize,
    },
    /// Time that does not increase.
    #[error(
        "samples.csv line {line}: time_s {got} does not increase (previous row {previous}); rows must be in time order"
    )]
    TimeOrder {
        /// Line in the file, from 1.
        line: usize,
        /// The previous row's time.
        previous: f64,
        /// This row's time.
        got: f64,
    },
}

/// Reads a rig-data folder's two files (their text; the caller reads the folder).
pub fn parse_rig_data(actuator_toml: &str, samples_csv: &str) -> Result<RigData, RigDataError> {
    let actuator = parse_actuator(actuator_toml)?;
    let (samples, extra_columns) = parse_samples_csv(samples_csv)?;
    Ok(RigData {
        actuator,
        samples,
        extra_columns,
    })
}

/// Reads `samples.csv`: the samples and the names of any extra columns.
pub fn parse_samples_csv(text: &str) -> Result<(Vec<RigSample>, Vec<String>), RigDataError> {
    // Spreadsheets write a byte-order mark; it is not part of the first column's name.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)));
    let (_, header) = lines.next().ok_or(RigDataError::Empty)?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    if names.len() < SAMPLE_COLUMNS.len() || names[..SAMPLE_COLUMNS.len()] != SAMPLE_COLUMNS {
        return Err(RigDataError::Header {
            found: header.chars().take(200).collect(),
        });
    }
    let extra = names[SAMPLE_COLUMNS.len()..]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut samples: Vec<RigSample> = Vec::new();
    for (line, row) in lines {
        if row.trim().is_empty() {
            continue;
        }
        if samples.len() >= crate::limits::MAX_RIG_SAMPLES {
            return Err(RigDataError::TooManySamples {
                limit: crate::limits::MAX_RIG_SAMPLES,
            });
        }
        let cells: Vec<&str> = row.split(',').collect();
        if cells.len() != names.len() {
            return Err(RigDataError::CellCount {
                line,
                expected: names.len(),
                got: cells.len(),
            });
        }
        let cell = |i: usize| -> Result<Option<f64>, RigDataError> {
            let c = cells[i].trim();
            if c.is_empty() {
                return Ok(None);
            }
            match c.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(Some(v)),
                _ => Err(RigDataError::Cell {
                    line,
                    column: SAMPLE_COLUMNS[i],
                    problem: format!("not a finite number: {:?}", short(c)),
                }),
            }
        };
        let required = |i: usize| -> Result<f64, RigDataError> {
            cell(i)?.ok_or(RigDataError::Cell {
                line,
                column: SAMPLE_COLUMNS[i],
                problem: "is empty; every sample needs it".into(),
            })
        };
        let sample = RigSample {
            time_s: required(0)?,
            pressure_cmd_pa: required(1)? * 1e3,
            pressure_pa: cell(2)?.map(|kpa| kpa * 1e3),
            axial_stretch: cell(3)?,
            radial_stretch: cell(4)?,
            twist_rad_per_m: cell(5)?,
        };
        check_sample(&sample, samples.last().map(|p| p.time_s)).map_err(|e| match e {
            SampleError::TimeOrder { previous, got } => RigDataError::TimeOrder {
                line,
                previous,
                got,
            },
            // Every cell was finite as written: only kPa to Pa can overflow.
            SampleError::NotFinite { column, .. } => RigDataError::Cell {
                line,
                column,
                problem: format!(
                    "{:?} kPa is too large a pressure (not a finite number in Pa)",
                    short(
                        cells[SAMPLE_COLUMNS
                            .iter()
                            .position(|c| *c == column)
                            .unwrap_or(0)]
                        .trim()
                    )
                ),
            },
            e => RigDataError::Cell {
                line,
                column: e.column(),
                problem: e.to_string(),
            },
        })?;
        samples.push(sample);
    }
    if samples.is_empty() {
        return Err(RigDataError::NoSamples);
    }
    Ok((samples, extra))
}

/// What is wrong with one sample by the rules of `samples.csv`, whatever it was read from.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SampleError {
    /// A value that is not a finite number (in SI: a kPa cell can overflow in Pa).
    #[error("not a finite number ({value})")]
    NotFinite {
        /// Column name.
        column: &'static str,
        /// The value (SI).
        value: f64,
    },
    /// A stretch of zero or less.
    #[error("a stretch must be > 0 (a ratio of lengths), got {value}")]
    NotPositive {
        /// Column name.
        column: &'static str,
        /// The value.
        value: f64,
    },
    /// Time that does not increase.
    #[error("time_s {got} does not increase (previous sample {previous})")]
    TimeOrder {
        /// The previous sample's time.
        previous: f64,
        /// This sample's time.
        got: f64,
    },
}

impl SampleError {
    /// The column (`samples.csv` name) the problem is in.
    pub fn column(&self) -> &'static str {
        match self {
            Self::NotFinite { column, .. } | Self::NotPositive { column, .. } => column,
            Self::TimeOrder { .. } => SAMPLE_COLUMNS[0],
        }
    }
}

/// Checks one sample by the rules [`parse_samples_csv`] applies to every row: finite values,
/// stretches above zero, time after `previous_time_s`. Exposed so that samples from
/// elsewhere (a recording) are held to the same rules as a folder before anything uses them.
pub fn check_sample(s: &RigSample, previous_time_s: Option<f64>) -> Result<(), SampleError> {
    let values = [
        Some(s.time_s),
        Some(s.pressure_cmd_pa),
        s.pressure_pa,
        s.axial_stretch,
        s.radial_stretch,
        s.twist_rad_per_m,
    ];
    for (column, v) in SAMPLE_COLUMNS.into_iter().zip(values) {
        if let Some(value) = v
            && !value.is_finite()
        {
            return Err(SampleError::NotFinite { column, value });
        }
    }
    for (column, v) in [
        (SAMPLE_COLUMNS[3], s.axial_stretch),
        (SAMPLE_COLUMNS[4], s.radial_stretch),
    ] {
        if let Some(value) = v
            && value <= 0.0
        {
            return Err(SampleError::NotPositive { column, value });
        }
    }
    if let Some(previous) = previous_time_s
        && s.time_s <= previous
    {
        return Err(SampleError::TimeOrder {
            previous,
            got: s.time_s,
        });
    }
    Ok(())
}

/// Writes `samples.csv` (the six columns), e.g. to export a recording or a simulated
/// characterisation in the rig-data form.
#[derive(Debug)]
pub struct SamplesCsvWriter<W: Write> {
    out: W,
    last_time_s: Option<f64>,
}

impl<W: Write> SamplesCsvWriter<W> {
    /// Writes the header.
    pub fn new(mut out: W) -> Result<Self, RigDataError> {
        writeln!(out, "{}", SAMPLE_COLUMNS.join(","))?;
        Ok(SamplesCsvWriter {
            out,
            last_time_s: None,
        })
    }

    /// Writes one sample (kPa in the file). Refuses what the reader would refuse: a time
    /// that does not increase, non-finite values.
    pub fn write(&mut self, s: &RigSample) -> Result<(), RigDataError> {
        let bad =
            |column: &'static str, problem: String| RigDataError::NotWritable { column, problem };
        if !s.time_s.is_finite() {
            return Err(bad("time_s", format!("must be finite, got {}", s.time_s)));
        }
        if !s.pressure_cmd_pa.is_finite() {
            return Err(bad(
                "pressure_cmd_kpa",
                format!("must be finite, got {}", s.pressure_cmd_pa),
            ));
        }
        if let Some(prev) = self.last_time_s
            && s.time_s <= prev
        {
            return Err(bad(
                "time_s",
                format!("{} does not increase (previous sample {prev})", s.time_s),
            ));
        }
        let opt = |v: Option<f64>, scale: f64| match v {
            Some(x) if x.is_finite() => format!("{}", x * scale),
            _ => String::new(),
        };
        writeln!(
            self.out,
            "{},{},{},{},{},{}",
            s.time_s,
            s.pressure_cmd_pa / 1e3,
            opt(s.pressure_pa, 1e-3),
            opt(s.axial_stretch, 1.0),
            opt(s.radial_stretch, 1.0),
            opt(s.twist_rad_per_m, 1.0)
        )?;
        self.last_time_s = Some(s.time_s);
        Ok(())
    }

    /// Flushes and returns the writer.
    pub fn into_inner(mut self) -> Result<W, RigDataError> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// A cell's text for a message, cut so a huge cell does not flood the terminal.
fn short(cell: &str) -> String {
    cell.chars().take(40).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str =
        "time_s,pressure_cmd_kpa,pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m";

    #[test]
    fn reads_values_gaps_and_extra_columns() {
        let text = format!(
            "\u{feff}{HEADER},temperature_c\r\n0,0,0.1,1,1,0,21\r\n0.5,10,9.8,,1.01,-0.5,21\n\n1.0,20,,1.002,,,21\n"
        );
        let (s, extra) = parse_samples_csv(&text).unwrap();
        assert_eq!(extra, ["temperature_c"]);
        assert_eq!(s.len(), 3);
        assert_eq!(s[1].pressure_cmd_pa, 10e3);
        assert_eq!(s[1].pressure_pa, Some(9.8e3));
        assert_eq!(s[1].axial_stretch, None);
        assert_eq!(s[1].twist_rad_per_m, Some(-0.5));
        assert_eq!(s[2].pressure_pa, None);
        assert_eq!(s[2].radial_stretch, None);
    }

    #[test]
    fn errors_name_the_line_and_column() {
        let cases = [
            ("", "empty"),
            ("time_s,pressure_kpa\n", "header must start with"),
            (&format!("{HEADER}\n") as &str, "no samples"),
            (
                &format!("{HEADER}\n0,1,1,1,1\n"),
                "line 2: expected 6 cells",
            ),
            (
                &format!("{HEADER}\n0,x,1,1,1,0\n"),
                "line 2, column pressure_cmd_kpa",
            ),
            (
                &format!("{HEADER}\n0,,1,1,1,0\n"),
                "column pressure_cmd_kpa: is empty",
            ),
            (
                &format!("{HEADER}\n0,1,1,1,1,0\n0,1,1,1,1,0\n"),
                "line 3: time_s 0 does not increase",
            ),
            (
                &format!("{HEADER}\n0,1,1,-1,1,0\n"),
                "column axial_stretch: a stretch must be > 0",
            ),
            (
                &format!("{HEADER}\nNaN,1,1,1,1,0\n"),
                "column time_s: not a finite number",
            ),
            (
                &format!("{HEADER}\n0,1,-1e308,1,1,0\n"),
                "column pressure_kpa: \"-1e308\" kPa is too large a pressure",
            ),
        ];
        for (text, want) in cases {
            let e = parse_samples_csv(text).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
            assert!(!e.contains('\n'), "one line: {e}");
        }
    }

    proptest::proptest! {
        /// Arbitrary text and arbitrary rows after a valid header never panic: a result or
        /// a one-line error.
        #[test]
        fn no_input_panics(
            text in ".{0,400}",
            rows in proptest::collection::vec("[0-9eE.,+\\- ]{0,60}", 0..8),
        ) {
            if let Err(e) = parse_samples_csv(&text) {
                proptest::prop_assert!(!e.to_string().contains('\n'));
            }
            let file = format!("{HEADER}\n{}\n", rows.join("\n"));
            match parse_samples_csv(&file) {
                Ok((s, _)) => {
                    for w in s.windows(2) {
                        proptest::prop_assert!(w[1].time_s > w[0].time_s);
                    }
                }
                Err(e) => proptest::prop_assert!(!e.to_string().contains('\n')),
            }
        }
    }

    #[test]
    fn check_sample_applies_the_rows_rules() {
        let ok = RigSample {
            time_s: 1.0,
            pressure_cmd_pa: 1e3,
            pressure_pa: None,
            axial_stretch: Some(1.0),
            radial_stretch: None,
            twist_rad_per_m: Some(-3.0),
        };
        assert_eq!(check_sample(&ok, Some(0.5)), Ok(()));
        let bad = |f: fn(&mut RigSample)| {
            let mut s = ok;
            f(&mut s);
            check_sample(&s, Some(0.5)).unwrap_err()
        };
        assert_eq!(
            bad(|s| s.pressure_pa = Some(f64::NAN)).column(),
            "pressure_kpa"
        );
        assert_eq!(
            bad(|s| s.radial_stretch = Some(0.0)).column(),
            "radial_stretch"
        );
        assert!(matches!(
            bad(|s| s.time_s = 0.5),
            SampleError::TimeOrder { .. }
        ));
    }

    #[test]
    fn written_samples_read_back() {
        let samples = [
            RigSample {
                time_s: 0.0,
                pressure_cmd_pa: 0.0,
                pressure_pa: Some(120.0),
                axial_stretch: Some(1.0),
                radial_stretch: Some(1.0),
                twist_rad_per_m: Some(0.0),
            },
            RigSample {
                time_s: 0.01,
                pressure_cmd_pa: 62_050.0,
                pressure_pa: None,
                axial_stretch: Some(1.0421),
                radial_stretch: None,
                twist_rad_per_m: Some(-12.5),
            },
        ];
        let mut w = SamplesCsvWriter::new(Vec::new()).unwrap();
        for s in &samples {
            w.write(s).unwrap();
        }
        assert!(w.write(&samples[0]).is_err(), "time must increase");
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        let (back, extra) = parse_samples_csv(&text).unwrap();
        assert!(extra.is_empty());
        for (a, b) in samples.iter().zip(&back) {
            assert_eq!(a.time_s, b.time_s);
            assert!((a.pressure_cmd_pa - b.pressure_cmd_pa).abs() < 1e-9);
            assert_eq!(a.pressure_pa.is_some(), b.pressure_pa.is_some());
            assert_eq!(a.axial_stretch, b.axial_stretch);
            assert_eq!(a.radial_stretch, b.radial_stretch);
            assert_eq!(a.twist_rad_per_m, b.twist_rad_per_m);
        }
    }
}
