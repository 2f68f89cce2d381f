//! `bevloc-host render`: one PNG per camera and a top-down PNG of the map around one pose.

use std::f64::consts::PI;

use anyhow::Context;
use bevloc_calib::Rig;
use bevloc_map::{BevRange, CompiledMap, LocalMap};
use bevloc_preprocess::PreprocessSpec;
use bevloc_sim::dataset::model_camera;
use bevloc_sim::look::Look;
use bevloc_sim::render::{RenderOptions, Renderer};
use bevloc_sim::{TrajectoryConfig, TrajectorySampler};
use nalgebra::{Isometry2, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::cli::RenderArgs;
use bevloc_board::inputs::{BadInput, PoseArg, load_rig, parse_pose};

use crate::sim::load_sim_world;
use crate::topdown::{TOPDOWN_M_PER_PX, draw_topdown};

/// Renders the rig (nominal extrinsics, the look of `--seed`) and the top-down view, then
/// prints one JSON object naming the pose (yaw in degrees) and the files written.
pub fn run(args: &RenderArgs) -> anyhow::Result<()> {
    let pose_arg = parse_pose(&args.pose)?;
    // The simulated world: the top-down view shows the dashes the cameras see.
    let map = load_sim_world(&args.map.map)?;
    let (rig, _) = load_rig(args.rig.rig.as_deref())?;

    let (world_from_vehicle, lanelet_id) = match pose_arg {
        PoseArg::Given { x_m, y_m, yaw_rad } => {
            (Isometry2::new(Vector2::new(x_m, y_m), yaw_rad), None)
        }
        PoseArg::Auto => {
            let config = TrajectoryConfig {
                lateral_offset_m: 0.0,
                ..TrajectoryConfig::default()
            };
            let sampler = TrajectorySampler::new(&map, config)?;
            let p = sampler.sample(&mut ChaCha8Rng::seed_from_u64(args.seed));
            (p.world_from_vehicle_true, Some(p.lanelet_id))
        }
    };

    // The runtime's own query both checks the pose (finite, on the map) and gives the
    // top-down picture exactly what the model's map branch would see.
    let compiled = CompiledMap::from_map(&map).context("cannot compile the map")?;
    let range = BevRange::PAPER;
    let mut local = LocalMap::new_boxed();
    compiled
        .query(&world_from_vehicle, &range, &mut local)
        .with_context(|| format!("pose {} is not usable", describe(&world_from_vehicle)))?;

    let cameras = if args.model_res {
        let spec = PreprocessSpec::EDGE_1600X900;
        let mut cams = Vec::with_capacity(rig.cameras.len());
        for c in &rig.cameras {
            spec.validate(c.width, c.height).map_err(|e| {
                BadInput(format!(
                    "--model-res: camera {} ({}x{}): {e}",
                    c.name, c.width, c.height
                ))
            })?;
            cams.push(model_camera(c, &spec));
        }
        cams
    } else {
        rig.cameras.clone()
    };
    let rig_used = Rig {
        name: rig.name.clone(),
        cameras,
    };

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create output folder {}", args.out.display()))?;
    let mut renderer = Renderer::new(&map);
    if !args.model_res {
        // Native frames are sampled at pixel centres, as the dataset's --native path does;
        // supersampling is what stands in for the area resize at model resolution.
        renderer.set_options(RenderOptions { supersample: 1 })?;
    }
    let look = Look::sample(args.seed);
    let images = renderer.render_rig(&rig_used, &world_from_vehicle, &look, false)?;
    let mut files = Vec::with_capacity(images.len() + 1);
    for img in &images {
        let path = args.out.join(format!("{}.png", img.name));
        img.save_png(&path)?;
        files.push(path.display().to_string());
    }
    let top = draw_topdown(&local, &range, TOPDOWN_M_PER_PX);
    let top_path = args.out.join("topdown.png");
    top.save(&top_path)
        .with_context(|| format!("cannot write {}", top_path.display()))?;
    files.push(top_path.display().to_string());

    let t = world_from_vehicle.translation.vector;
    let summary = serde_json::json!({
        "map": map.name,
        "rig": rig.name,
        "pose": {
            "x_m": t.x,
            "y_m": t.y,
            "yaw_deg": world_from_vehicle.rotation.angle() * 180.0 / PI,
        },
        "lanelet_id": lanelet_id,
        "elements_in_range": local.len(),
        "has_longitudinal_cue": local.has_longitudinal_cue(),
        "model_res": args.model_res,
        "files": files,
    });
    println!("{summary}");
    Ok(())
}

fn describe(p: &Isometry2<f64>) -> String {
    let t = p.translation.vector;
    format!(
        "({:.2} m, {:.2} m, {:.2} deg)",
        t.x,
        t.y,
        p.rotation.angle().to_degrees()
    )
}
