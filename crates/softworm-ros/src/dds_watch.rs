//! Watching RustDDS's own threads: the participant's event loop and its discovery thread end
//! for good on an interrupted `poll` (RustDDS 0.15), and nothing in its API says so.

use std::path::Path;

/// The threads of this process whose name begins with RustDDS's prefix: (tid, name).
pub(crate) fn rustdds_threads() -> Vec<(u32, String)> {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return Vec::new();
    };
    dir.filter_map(|e| e.ok())
        .filter_map(|e| {
            let tid: u32 = e.file_name().to_str()?.parse().ok()?;
            let name = std::fs::read_to_string(e.path().join("comm")).ok()?;
            let name = name.trim().to_string();
            name.starts_with("RustDDS").then_some((tid, name))
        })
        .collect()
}

/// The RustDDS threads a participant started.
pub(crate) struct DdsWatch {
    threads: Vec<(u32, String)>,
}

impl DdsWatch {
    /// The RustDDS threads that exist now and did not in `before`.
    pub(crate) fn since(before: &[(u32, String)]) -> DdsWatch {
        let threads = rustdds_threads()
            .into_iter()
            .filter(|t| !before.iter().any(|b| b.0 == t.0))
            .collect();
        DdsWatch { threads }
    }

    /// How many are watched.
    pub(crate) fn len(&self) -> usize {
        self.threads.len()
    }

    /// Which of them ended, if any, in words.
    pub(crate) fn dead(&self) -> Option<String> {
        let gone: Vec<&str> = self
            .threads
            .iter()
            .filter(|(tid, name)| {
                let comm = Path::new("/proc/self/task")
                    .join(tid.to_string())
                    .join("comm");
                std::fs::read_to_string(comm).map_or(true, |n| n.trim() != name)
            })
            .map(|(_, n)| n.as_str())
            .collect();
        (!gone.is_empty()).then(|| {
            format!(
                "the DDS participant died ({} ended: RustDDS stops on an interrupted poll, as \
                 after SIGSTOP/SIGCONT)",
                gone.join(", ")
            )
        })
    }
}
