//! The step end to end on simulated frames: determinism, statuses and bad input.

mod common;

use bevloc_capture::{FrameSet, FrameSource, PixelFormat, StreamSpec};
use bevloc_core::MAP_ELEMENTS;
use bevloc_map::{DashPhase, ElementClass, MapElement, Shape};
use bevloc_runtime::{
    CameraFault, CameraFaultAt, Localizer, LocalizerOptions, Pose2, SetupError, Status, StepError,
};
use common::*;
use nalgebra::Point2;

#[test]
fn the_same_inputs_give_the_same_bits_across_runs_and_thread_counts() {
    let (map, rig, b) = (map(), rig(), bundle("f32"));
    let (src, sets) = sets(&map, &rig, 2);
    let mut one = localizer(&b, &rig, &map, &src, 1);
    let mut two = localizer(&b, &rig, &map, &src, 2);
    for set in &sets {
        let init = set.initial.unwrap();
        let a = one.step(set, init).unwrap();
        let a2 = one.step(set, init).unwrap();
        let c = two.step(set, init).unwrap();
        let bits = |e: &bevloc_runtime::PoseEstimate| {
            let p = e.world_from_vehicle;
            [p.x_m, p.y_m, p.yaw_rad, e.delta[0], e.delta[1], e.delta[2]].map(f64::to_bits)
        };
        assert_eq!(bits(&a), bits(&a2), "second run differs");
        assert_eq!(bits(&a), bits(&c), "two threads differ from one");
        assert_eq!(a.status, Status::Ok, "{a:?}");
        // The shipped head's sigma: positive, finite and as deterministic as the pose.
        let sigma = a.sigma.expect("the shipped matching head outputs a sigma");
        assert!(sigma.iter().all(|s| s.is_finite() && *s > 0.0), "{sigma:?}");
        assert_eq!(
            a.sigma.map(|s| s.map(f64::to_bits)),
            a2.sigma.map(|s| s.map(f64::to_bits))
        );
        assert_eq!(
            a.sigma.map(|s| s.map(f64::to_bits)),
            c.sigma.map(|s| s.map(f64::to_bits))
        );
    }
}

/// int8 runs and stays near f32 over a few frames. Not frame by frame to a few centimetres:
/// the matching head reads its pose off the peak of a score volume, and a quantized score
/// can move the peak by one 0.25 m phase on one frame (the shipped G bundles: 0.09 m on the
/// first set); a broken quantization (such as the saturated softmax once found here, 0.38 m
/// off) moves every frame. Over the benchmark, int8 is within 4 % of f32 (model/README.md).
#[test]
fn int8_runs_and_stays_near_f32() {
    const FRAMES: usize = 4;
    let (map, rig) = (map(), rig());
    let (src, sets) = sets(&map, &rig, FRAMES);
    let mut f = localizer(&bundle("f32"), &rig, &map, &src, 2);
    let mut q = localizer(&bundle("int8-qop"), &rig, &map, &src, 2);
    let mut diff = [0.0f64; 3];
    for set in &sets {
        let init = set.initial.unwrap();
        let (a, c) = (f.step(set, init).unwrap(), q.step(set, init).unwrap());
        for k in 0..3 {
            let d = (a.delta[k] - c.delta[k]).abs();
            // One frame: within one cell (0.5 m) and one yaw step (0.5 deg).
            let bound = if k == 2 { 0.5f64.to_radians() } else { 0.5 };
            assert!(d < bound, "axis {k}: {:?} vs {:?}", a.delta, c.delta);
            diff[k] += d / FRAMES as f64;
        }
    }
    eprintln!("int8 against f32, mean |d delta| over {FRAMES} sets: {diff:?}");
    assert!(diff[0] < 0.08 && diff[1] < 0.08, "{diff:?}");
    assert!(diff[2] < 0.2f64.to_radians(), "{diff:?}");
}

#[test]
fn a_missing_camera_degrades_and_no_camera_is_an_error() {
    let (map, rig, b) = (map(), rig(), bundle("f32"));
    let (src, mut sets) = sets(&map, &rig, 1);
    let mut loc = localizer(&b, &rig, &map, &src, 2);
    let init = sets[0].initial.unwrap();
    sets[0].slots[4].mark_missing();
    let est = loc.step(&sets[0], init).unwrap();
    assert_eq!(est.status, Status::Degraded);
    assert_eq!(est.missing_cameras.as_slice(), &[4]);
    assert_eq!(
        est.camera_faults.as_slice(),
        &[CameraFaultAt {
            camera: 4,
            fault: CameraFault::NoFrame
        }]
    );
    for s in sets[0].slots.iter_mut() {
        s.mark_missing();
    }
    assert!(matches!(
        loc.step(&sets[0], init),
        Err(StepError::NoCameras)
    ));
}

#[test]
fn a_map_denser_than_the_head_reads_degrades_the_frame() {
    let (map, rig, mut b) = (map(), rig(), bundle("f32"));
    let (src, sets) = sets(&map, &rig, 1);
    let init = sets[0].initial.unwrap();
    let full = localizer(&b, &rig, &map, &src, 1)
        .step(&sets[0], init)
        .unwrap();
    assert_eq!(full.status, Status::Ok);
    // The same bundle declaring that its head reads 8 vectors: fewer than this map writes.
    b.manifest.map_tensor.as_mut().unwrap().splat_vectors = Some(8);
    let est = localizer(&b, &rig, &map, &src, 1)
        .step(&sets[0], init)
        .unwrap();
    assert_eq!(est.status, Status::Degraded);
    assert!(est.missing_cameras.is_empty());
}

#[test]
fn cues_left_out_by_the_encoder_degrade_the_frame() {
    let (map, rig, b) = (map(), rig(), bundle("f32"));
    let (src, sets) = sets(&map, &rig, 1);
    let init = sets[0].initial.unwrap();
    // 48 poles (longitudinal cues) around the initial pose, beside what the map already has
    // there: more cue elements than the encoder's MAX_ELEMENTS slots.
    let mut dense = map.clone();
    for k in 0..48 {
        let (dx, dy) = (-12.0 + (k % 8) as f64 * 3.0, -9.0 + (k / 8) as f64 * 3.0);
        dense.elements.push(MapElement {
            id: 9_000_000 + k,
            class: ElementClass::Pole,
            shape: Shape::Point,
            parts: vec![vec![Point2::new(init.x_m + dx, init.y_m + dy)]],
            ends_are_real: true,
            dash: DashPhase::Solid,
            boundary: None,
            width_m: 0.3,
            height_m: 3.0,
        });
    }
    let est = localizer(&b, &rig, &dense, &src, 1)
        .step(&sets[0], init)
        .unwrap();
    assert!(
        est.map_elements as usize > MAP_ELEMENTS,
        "{}",
        est.map_elements
    );
    assert_eq!(est.status, Status::Degraded, "{est:?}");
    assert!(est.missing_cameras.is_empty());
}

#[test]
fn nan_and_off_map_initial_poses_are_refused_before_inference() {
    let (map, rig, b) = (map(), rig(), bundle("f32"));
    let (src, sets) = sets(&map, &rig, 1);
    let mut loc = localizer(&b, &rig, &map, &src, 1);
    let err = loc
        .step(&sets[0], Pose2::new(f64::NAN, 0.0, 0.0))
        .unwrap_err();
    assert!(
        matches!(err, StepError::InitialPose(_)) && err.to_string().contains("not finite"),
        "{err}"
    );
    let err = loc.step(&sets[0], Pose2::new(1e6, 1e6, 0.0)).unwrap_err();
    assert!(err.to_string().contains("outside the map"), "{err}");
}

#[test]
fn too_few_map_elements_pass_the_initial_pose_through_flagged() {
    let (map, rig, b) = (map(), rig(), bundle("f32"));
    let (src, sets) = sets(&map, &rig, 1);
    let mut loc = Localizer::new(
        &b,
        &rig,
        &map,
        src.streams(),
        LocalizerOptions {
            threads: 1,
            min_elements: 10_000,
        },
    )
    .unwrap();
    let p = sets[0].initial.unwrap();
    let est = loc.step(&sets[0], p).unwrap();
    assert_eq!(est.status, Status::Unconstrained);
    assert_eq!(est.world_from_vehicle, p);
    assert_eq!(est.delta, [0.0; 3]);
    assert_eq!(est.sigma, None);
}

#[test]
fn frames_of_the_wrong_size_or_format_are_named() {
    let (map, rig, b) = (map(), rig(), bundle("f32"));
    let (src, sets) = sets(&map, &rig, 1);
    // At setup: a stream that is not the rig's size.
    let mut streams = src.streams().to_vec();
    streams[2].width = 1280;
    streams[2].height = 720;
    let err = Localizer::new(&b, &rig, &map, &streams, LocalizerOptions::default())
        .err()
        .unwrap();
    assert!(matches!(err, SetupError::Stream { .. }), "{err}");
    assert!(
        err.to_string().contains("CAM_FRONT_RIGHT") && err.to_string().contains("1280x720"),
        "{err}"
    );
    // At a step: a set made for other streams.
    let mut loc = localizer(&b, &rig, &map, &src, 1);
    let mut other = src.streams().to_vec();
    other[1] = StreamSpec {
        format: PixelFormat::Yuyv,
        ..other[1].clone()
    };
    let wrong = FrameSet::new(&other).unwrap();
    let err = loc.step(&wrong, sets[0].initial.unwrap()).unwrap_err();
    assert!(
        matches!(err, StepError::Frames(_)) && err.to_string().contains("CAM_FRONT"),
        "{err}"
    );
}

#[test]
fn a_rig_that_is_not_the_models_is_refused() {
    let (map, mut rig, b) = (map(), rig(), bundle("f32"));
    let (src, _) = sets(&map, &rig, 1);
    rig.cameras.swap(0, 1);
    let err = Localizer::new(&b, &rig, &map, src.streams(), LocalizerOptions::default())
        .err()
        .unwrap();
    assert!(matches!(err, SetupError::RigMismatch { .. }), "{err}");
}

#[test]
fn yuyv_and_mjpeg_frames_localize_like_rgb() {
    // The same rendered frames, re-encoded as YUYV and MJPEG, give a pose close to RGB's.
    let (map, rig, b) = (map(), rig(), bundle("f32"));
    let (src, sets) = sets(&map, &rig, 1);
    let init = sets[0].initial.unwrap();
    let rgb = localizer(&b, &rig, &map, &src, 2)
        .step(&sets[0], init)
        .unwrap();
    for format in [PixelFormat::Yuyv, PixelFormat::Mjpeg] {
        let streams: Vec<StreamSpec> = src
            .streams()
            .iter()
            .map(|s| StreamSpec {
                format,
                ..s.clone()
            })
            .collect();
        let mut set = FrameSet::new(&streams).unwrap();
        for (dst, s) in set.slots.iter_mut().zip(&sets[0].slots) {
            let bytes = encode(format, s.bytes(), s.spec.width, s.spec.height);
            dst.fill(&bytes, s.stamp_ns, 0).unwrap();
        }
        let mut loc =
            Localizer::new(&b, &rig, &map, &streams, LocalizerOptions::default()).unwrap();
        let est = loc.step(&set, init).unwrap();
        assert_eq!(est.status, Status::Ok);
        let (p, q) = (est.world_from_vehicle, rgb.world_from_vehicle);
        assert!(
            (p.x_m - q.x_m).abs() < 0.15 && (p.y_m - q.y_m).abs() < 0.15,
            "{format}: {est:?} vs {rgb:?}"
        );
    }
}

fn encode(format: PixelFormat, rgb: &[u8], w: u32, h: u32) -> Vec<u8> {
    match format {
        PixelFormat::Mjpeg => {
            let mut out = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 92)
                .encode(rgb, w, h, image::ExtendedColorType::Rgb8)
                .unwrap();
            out
        }
        PixelFormat::Yuyv => {
            // BT.601 limited range, the inverse of the decoder's conversion.
            let mut out = Vec::with_capacity(rgb.len() / 3 * 2);
            for px in rgb.chunks_exact(6) {
                let yuv = |p: &[u8]| {
                    let (r, g, b) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                    let y = 16.0 + 0.257 * r + 0.504 * g + 0.098 * b;
                    let u = 128.0 - 0.148 * r - 0.291 * g + 0.439 * b;
                    let v = 128.0 + 0.439 * r - 0.368 * g - 0.071 * b;
                    (y, u, v)
                };
                let (y0, u0, v0) = yuv(&px[0..3]);
                let (y1, u1, v1) = yuv(&px[3..6]);
                let c = |x: f64| x.round().clamp(0.0, 255.0) as u8;
                out.extend_from_slice(&[c(y0), c((u0 + u1) / 2.0), c(y1), c((v0 + v1) / 2.0)]);
            }
            out
        }
        PixelFormat::Rgb24 => rgb.to_vec(),
    }
}
