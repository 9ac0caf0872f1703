//! Attachments: whole files carried inside a recording (the daemon's configuration, a
//! calibration report), so a recording says what produced it.

/// A file to carry in a recording ([`crate::Recorder::attach`],
/// [`crate::RotatingRecorder::attach`]).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Attachment {
    /// The file's name (e.g. `worm.toml`).
    pub name: String,
    /// Its media type (e.g. `application/toml`, `application/json`, `text/plain`).
    pub media_type: String,
    /// When it was recorded (ns since the run's epoch).
    pub log_time_ns: u64,
    /// When the file was made (ns since the run's epoch; 0 = unknown).
    pub create_time_ns: u64,
    /// Its bytes.
    pub data: Vec<u8>,
}

impl Attachment {
    /// A TOML configuration file, recorded at `log_time_ns`.
    pub fn toml(name: &str, text: &str, log_time_ns: u64) -> Attachment {
        Attachment {
            name: name.to_string(),
            media_type: "application/toml".to_string(),
            log_time_ns,
            create_time_ns: 0,
            data: text.as_bytes().to_vec(),
        }
    }
}
