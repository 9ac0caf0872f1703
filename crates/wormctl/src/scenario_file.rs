//! Reading a scenario (`worm.toml`) and the controller's beliefs (`--actuator`) for the
//! commands that run the simulated worm or drive a rig (`sim`, `drive`).

use crate::error::bad_input;
use crate::output::{MAX_TEXT_INPUT_BYTES, read_input};
use anyhow::Result;
use softworm_config::Scenario;
use softworm_config::load_scenario_with_warnings;
use std::path::{Path, PathBuf};

/// Reads a `worm.toml` (relative actuator paths resolve against its folder), or the
/// built-in worm without one, and says every file it read: the `worm.toml` and each
/// actuator file it names. They are all inputs for [`crate::output::check_outputs`], so no
/// output can overwrite one of them. Every error is bad input and names the file.
pub(crate) fn load_scenario_with_inputs(path: Option<&Path>) -> Result<(Scenario, Vec<PathBuf>)> {
    let Some(path) = path else {
        return Ok((Scenario::paper_worm(), Vec::new()));
    };
    let text = read_input(path, MAX_TEXT_INPUT_BYTES, "config")?;
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let read = std::cell::RefCell::new(vec![path.to_path_buf()]);
    let (sc, warnings) = load_scenario_with_warnings(&text, &|p| {
        let file = dir.join(p);
        read.borrow_mut().push(file.clone());
        // The loader's own message names the key; the path is in this one.
        read_input(&file, MAX_TEXT_INPUT_BYTES, "actuator file").map_err(|e| e.to_string())
    })
    .map_err(|e| bad_input(format!("{}: {e}", path.display())))?;
    // The same warnings `model sweep` prints for an actuator file, for every segment's.
    for w in warnings {
        eprintln!("warning: {}: {w}", path.display());
    }
    Ok((sc, read.into_inner()))
}

/// The files `--actuator SEGMENT=FILE` beliefs name (inputs for the output checks).
pub(crate) fn belief_files(specs: &[String]) -> Vec<PathBuf> {
    specs
        .iter()
        .filter_map(|s| s.split_once('=').map(|(_, f)| PathBuf::from(f)))
        .collect()
}

/// `--actuator SEGMENT=FILE` (repeatable): the controller's belief about those segments
/// becomes the file's actuator (e.g. `wormctl calibrate --out-actuator`); the simulated
/// plant keeps its own copy, and the tube is the scenario's.
pub(crate) fn apply_beliefs(sc: &mut Scenario, specs: &[String]) -> Result<()> {
    for spec in specs {
        let (seg, file) = spec
            .split_once('=')
            .ok_or_else(|| bad_input(format!("--actuator {spec:?}: write SEGMENT=FILE")))?;
        let i = softworm_config::segment_index(sc, seg)
            .ok_or_else(|| bad_input(format!("--actuator {spec:?}: no segment named {seg:?}")))?;
        let text = read_input(Path::new(file), MAX_TEXT_INPUT_BYTES, "--actuator")?;
        let parsed = softworm_formats::parse_actuator(&text)
            .map_err(|e| bad_input(format!("--actuator {file}: {e}")))?;
        sc.believe(i, parsed.params);
    }
    Ok(())
}
