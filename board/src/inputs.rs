//! Loading the inputs of a subcommand, and telling bad input from other failures.

use std::fmt;
use std::path::{Path, PathBuf};

use anyhow::Context;
use bevloc_calib::Rig;
use bevloc_map::HdMap;

/// An error in the binary's own input (a flag, a profile key, a pose file): kind
/// [`ErrorKind::Input`](bevloc_core::ErrorKind::Input), exit code 2. Library errors keep their
/// own type and say their kind themselves (see [`crate::exit::kind_of`]).
#[derive(Debug)]
pub struct BadInput(pub String);

impl fmt::Display for BadInput {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// Loads a Lanelet2 map with the default options.
pub fn load_map(path: &Path) -> anyhow::Result<HdMap> {
    let map = bevloc_map::load_map(path, &bevloc_map::LoadOptions::default())
        .context("cannot load map")?; // MapError names the file, line and way.
    log::info!(
        "map {}: {} elements, {} lanelets",
        map.name,
        map.elements.len(),
        map.lanelets.len()
    );
    Ok(map)
}

/// The rig path: the flag, else the source tree's default rig if it exists.
pub fn rig_path(flag: Option<&Path>) -> anyhow::Result<PathBuf> {
    if let Some(p) = flag {
        return Ok(p.to_path_buf());
    }
    let default = bevloc_calib::rig::default_rig_path();
    if default.is_file() {
        Ok(default)
    } else {
        Err(BadInput(format!(
            "--rig is required: the default rig {} is not there (not run from a source tree)",
            default.display()
        ))
        .into())
    }
}

/// Loads the rig (see [`rig_path`]).
pub fn load_rig(flag: Option<&Path>) -> anyhow::Result<(Rig, PathBuf)> {
    let path = rig_path(flag)?;
    let rig = Rig::load(&path).context("cannot load rig")?; // CalibError names file and camera.
    log::info!("rig {}: {} cameras", rig.name, rig.cameras.len());
    Ok((rig, path))
}

/// A pose given on the command line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoseArg {
    /// x m, y m, yaw rad (the command line says degrees; converted here).
    Given { x_m: f64, y_m: f64, yaw_rad: f64 },
    /// Pick one on a lanelet.
    Auto,
}

/// Parses `X,Y,YAW_DEG` or `auto`. Non-finite numbers are refused here, by name.
pub fn parse_pose(text: &str) -> Result<PoseArg, BadInput> {
    if text.trim().eq_ignore_ascii_case("auto") {
        return Ok(PoseArg::Auto);
    }
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [x, y, yaw] = parts.as_slice() else {
        return Err(BadInput(format!(
            "--pose {text:?}: expected X,Y,YAW (metres, metres, degrees) or auto"
        )));
    };
    let num = |name: &str, s: &str| -> Result<f64, BadInput> {
        let v: f64 = s
            .parse()
            .map_err(|_| BadInput(format!("--pose {text:?}: {name} {s:?} is not a number")))?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(BadInput(format!(
                "--pose {text:?}: {name} is {v}, it must be finite"
            )))
        }
    };
    Ok(PoseArg::Given {
        x_m: num("X", x)?,
        y_m: num("Y", y)?,
        yaw_rad: num("YAW", yaw)?.to_radians(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_parse_in_degrees_and_refuse_nan() {
        let PoseArg::Given { x_m, y_m, yaw_rad } = parse_pose("1.5, -2,90").unwrap() else {
            panic!("not a pose")
        };
        assert_eq!((x_m, y_m), (1.5, -2.0));
        assert!((yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert_eq!(parse_pose("AUTO").unwrap(), PoseArg::Auto);
        assert!(parse_pose("nan,0,0").unwrap_err().0.contains("finite"));
        assert!(parse_pose("1,2").unwrap_err().0.contains("X,Y,YAW"));
        assert!(parse_pose("1,b,3").unwrap_err().0.contains("\"b\""));
    }
}
