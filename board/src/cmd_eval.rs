//! `bevloc eval`: accuracy and latency of one or more bundles on the same simulated frames.

use std::path::{Path, PathBuf};

use anyhow::Context;
use bevloc_capture::{FrameSet, FrameSource};
use bevloc_runtime::{
    SimOptions, SimPath, SimSource, Status, error_in_vehicle, from_xyyaw, to_xyyaw,
};
use bevloc_sim::Perturbation;
use serde_json::json;

use crate::cli::{EvalArgs, SHIPPED_MODELS};
use crate::inputs::{load_rig, load_sim_world};
use crate::session::{axes, localizer, mae, open_bundle, quantile, tree_path};

/// Per model: errors (lon m, lat m, yaw rad) and step latency.
struct Track {
    name: String,
    errs: Vec<[f64; 3]>,
    latency_ms: Vec<f64>,
    status: [usize; 3],
    coverage: Coverage,
}

/// How well the network's per-frame sigma covers its errors: per axis, the frames whose
/// |error| is at most one sigma. The error is `delta` against the true `init_from_true`, axis
/// by axis in the initial vehicle frame, the frame the sigma is given in (not the true
/// vehicle frame of the MAE columns). A calibrated sigma covers about 0.683 of the frames.
#[derive(Debug, Default)]
struct Coverage {
    /// Frames whose estimate carried a sigma.
    frames: usize,
    /// Of those, per axis (x m, y m, yaw rad): |error| <= sigma.
    within: [usize; 3],
}

impl Coverage {
    fn add(&mut self, delta: [f64; 3], true_delta: [f64; 3], sigma: [f64; 3]) {
        use std::f64::consts::{PI, TAU};
        self.frames += 1;
        for k in 0..3 {
            let mut e = delta[k] - true_delta[k];
            if k == 2 {
                // Both yaws are in (-pi, pi]: their difference is wrapped back into it.
                e = (e + PI).rem_euclid(TAU) - PI;
            }
            if e.abs() <= sigma[k] {
                self.within[k] += 1;
            }
        }
    }

    /// The fractions per axis; `None` when no estimate carried a sigma (a bundle whose head
    /// has no sigma output), so such a model's report is unchanged.
    fn json(&self) -> Option<serde_json::Value> {
        (self.frames > 0).then(|| {
            let f = |k: usize| self.within[k] as f64 / self.frames as f64;
            json!({"longitudinal": f(0), "lateral": f(1), "yaw": f(2), "frames": self.frames})
        })
    }
}

fn summary(errs: &[[f64; 3]]) -> (serde_json::Value, serde_json::Value) {
    let [lon, lat, yaw] = axes(errs);
    let abs = |v: &[f64]| v.iter().map(|x| x.abs()).collect::<Vec<_>>();
    (
        json!({"lateral_m": mae(&lat), "longitudinal_m": mae(&lon), "yaw_deg": mae(&yaw)}),
        json!({"lateral_m": quantile(&abs(&lat), 0.9), "longitudinal_m": quantile(&abs(&lon), 0.9),
               "yaw_deg": quantile(&abs(&yaw), 0.9)}),
    )
}

pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let map = load_sim_world(&args.map.map)?;
    let (rig, _) = load_rig(args.rig.rig.as_deref())?;
    let dirs: Vec<PathBuf> = if args.model.is_empty() {
        SHIPPED_MODELS.iter().map(|m| tree_path(m)).collect()
    } else {
        args.model.clone()
    };
    let mut source = SimSource::new(
        &map,
        &rig,
        SimOptions {
            seed: args.seed,
            path: SimPath::Random {
                frames: args.frames,
            },
            perturbation: Perturbation::PAPER,
            period_ns: 100_000_000,
        },
    )
    .context("cannot set up the simulated poses")?;
    let mut locs = Vec::new();
    let mut tracks = Vec::new();
    for d in &dirs {
        let b = open_bundle(d)?;
        tracks.push(Track {
            name: b.manifest.variant.clone(),
            errs: Vec::new(),
            latency_ms: Vec::new(),
            status: [0; 3],
            coverage: Coverage::default(),
        });
        locs.push(localizer(&b, &rig, &map, source.streams(), args.threads)?);
    }
    let mut initial_errs = Vec::new();
    let mut set = FrameSet::new(source.streams())?;
    let bar = indicatif::ProgressBar::new(source.len() as u64);
    let mut i = 0;
    while source.next_set(&mut set)? {
        let (Some(init), Some(truth)) = (set.initial, set.truth) else {
            anyhow::bail!("simulated set {i} has no initial or true pose");
        };
        let (init, truth) = (from_xyyaw(init), from_xyyaw(truth));
        initial_errs.push(error_in_vehicle(&init, &truth));
        // What the network should have found: `init_from_true`, the frame of its sigma.
        let true_delta = to_xyyaw(&(init.inverse() * truth));
        for (loc, t) in locs.iter_mut().zip(&mut tracks) {
            let est = loc
                .step(&set, &init)
                .with_context(|| format!("frame {i}"))?;
            t.errs.push(error_in_vehicle(
                &from_xyyaw([est.x, est.y, est.yaw]),
                &truth,
            ));
            t.latency_ms.push(est.latency.total_ms);
            if let Some(sigma) = est.sigma {
                t.coverage.add(est.delta, true_delta, sigma);
            }
            t.status[match est.status {
                Status::Ok => 0,
                Status::Degraded => 1,
                Status::Unconstrained => 2,
            }] += 1;
        }
        bar.inc(1);
        i += 1;
    }
    bar.finish_and_clear();
    let (init_mae, init_p90) = summary(&initial_errs);
    println!(
        "bevloc eval: {} frames on {}, seed {}, {} thread(s)\n",
        i, map.name, args.seed, args.threads
    );
    println!(
        "| | lateral MAE (m) | lateral p90 (m) | longitudinal MAE (m) | longitudinal p90 (m) | yaw MAE (deg) | yaw p90 (deg) | latency p50 (ms) | latency p99 (ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let row = |name: &str, m: &serde_json::Value, p: &serde_json::Value, l: Option<(f64, f64)>| {
        let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
        let (l50, l99) = l.map_or(("".to_string(), "".to_string()), |(a, b)| {
            (format!("{a:.1}"), format!("{b:.1}"))
        });
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {l50} | {l99} |",
            f(m, "lateral_m"),
            f(p, "lateral_m"),
            f(m, "longitudinal_m"),
            f(p, "longitudinal_m"),
            f(m, "yaw_deg"),
            f(p, "yaw_deg")
        );
    };
    row("initial (unrefined)", &init_mae, &init_p90, None);
    let mut models = Vec::new();
    for t in &tracks {
        let (m, p) = summary(&t.errs);
        let (l50, l99) = (quantile(&t.latency_ms, 0.5), quantile(&t.latency_ms, 0.99));
        row(&t.name, &m, &p, Some((l50, l99)));
        let mut model = json!({
            "variant": t.name, "mae": m, "p90": p,
            "latency_ms": {"p50": l50, "p99": l99},
            "status": {"ok": t.status[0], "degraded": t.status[1], "unconstrained": t.status[2]},
        });
        if let Some(c) = t.coverage.json() {
            model["sigma_coverage"] = c;
        }
        models.push(model);
    }
    // Only for models whose head gives a sigma: the report of the others is as it was.
    let covered: Vec<_> = tracks
        .iter()
        .filter_map(|t| Some((&t.name, t.coverage.json()?)))
        .collect();
    if !covered.is_empty() {
        println!(
            "\n| one-sigma coverage (0.683: calibrated) | longitudinal | lateral | yaw | frames |"
        );
        println!("|---|---|---|---|---|");
        for (name, c) in &covered {
            let f = |k: &str| c[k].as_f64().unwrap_or(f64::NAN);
            println!(
                "| {name} | {:.3} | {:.3} | {:.3} | {} |",
                f("longitudinal"),
                f("lateral"),
                f("yaw"),
                c["frames"]
            );
        }
    }
    if let Some(path) = &args.json {
        let first = &models[0];
        let mut out = json!({
            "frames": i, "seed": args.seed, "map": map.name, "threads": args.threads,
            "command": std::env::args().collect::<Vec<_>>().join(" "),
            "mae": first["mae"], "p90": first["p90"], "latency_ms": first["latency_ms"],
            "variant": first["variant"],
            "initial_mae": init_mae, "initial_p90": init_p90,
            "models": models,
        });
        if let Some(c) = first.get("sigma_coverage") {
            out["sigma_coverage"] = c.clone();
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        std::fs::write(path, serde_json::to_string_pretty(&out)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let png = path.with_extension("cdf.png");
        let mut curves = vec![("initial", [150u8, 150, 150], initial_errs.clone())];
        let colors = [[40u8, 120, 255], [255, 120, 40], [40, 200, 80]];
        for (t, c) in tracks.iter().zip(colors.iter().cycle()) {
            curves.push((t.name.as_str(), *c, t.errs.clone()));
        }
        cdf_png(&png, &curves)?;
        println!("\nwrote {} and {}", path.display(), png.display());
    }
    Ok(())
}

/// One curve of the CDF plot: its name, colour and errors (lon m, lat m, yaw rad).
type Curve<'a> = (&'a str, [u8; 3], Vec<[f64; 3]>);

/// Three panels (longitudinal 0-3 m, lateral 0-1.5 m, yaw 0-3 deg), each the fraction of
/// frames (y, 0-1) with |error| below x; one colour per curve (legend in the eval output:
/// grey initial, then blue, orange, green for the models in order).
fn cdf_png(path: &Path, curves: &[Curve<'_>]) -> anyhow::Result<()> {
    let (pw, ph, pad) = (400u32, 300u32, 20u32);
    let (w, h) = (3 * pw, ph);
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let limits = [3.0, 1.5, 3.0];
    for (k, lim) in limits.iter().enumerate() {
        let x0 = k as u32 * pw + pad;
        let (iw, ih) = (pw - 2 * pad, ph - 2 * pad);
        for x in x0..x0 + iw {
            img.put_pixel(x, pad + ih, image::Rgb([0, 0, 0]));
        }
        for y in pad..pad + ih {
            img.put_pixel(x0, y, image::Rgb([0, 0, 0]));
        }
        for (_, color, errs) in curves {
            let mut v: Vec<f64> = errs
                .iter()
                .map(|e| {
                    if k == 2 {
                        e[k].to_degrees().abs()
                    } else {
                        e[k].abs()
                    }
                })
                .collect();
            v.sort_by(f64::total_cmp);
            for px in 0..iw {
                let xv = lim * f64::from(px) / f64::from(iw);
                let frac = v.partition_point(|&e| e <= xv) as f64 / v.len().max(1) as f64;
                let py = pad + ih - (frac * f64::from(ih)).round() as u32;
                for dy in 0..2 {
                    let y = (py + dy).min(h - 1);
                    img.put_pixel(x0 + px, y, image::Rgb(*color));
                }
            }
        }
    }
    img.save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_counts_errors_within_one_sigma_per_axis() {
        let mut c = Coverage::default();
        assert_eq!(c.json(), None, "no sigma, no coverage");
        let sigma = [0.5, 0.2, 0.1];
        // Within on x and yaw, outside on y.
        c.add([1.0, 0.0, 0.0], [1.4, 0.3, 0.005], sigma);
        // Outside on x; y exactly at one sigma counts as within; yaw across +-pi is close.
        c.add([0.0, 0.2, 3.1], [0.6, 0.0, -3.1], sigma);
        let v = c.json().unwrap();
        assert_eq!(v["frames"], 2);
        assert_eq!(v["longitudinal"], 0.5);
        assert_eq!(v["lateral"], 0.5);
        assert_eq!(v["yaw"], 1.0);
    }
}
