//! Renderer tests: determinism, geometry against the camera model on real maps, the cheap
//! path against native render + resize, and the render-check images.

use std::path::PathBuf;
use std::sync::OnceLock;

use bevloc_calib::{Camera, Rig};
use bevloc_map::{ElementClass, HdMap, LaneletKind, LoadOptions, Shape as MapShape, load_map};
use bevloc_preprocess::{PreprocessSpec, Resizer};
use nalgebra::{Isometry2, Point2, Point3, Vector2};

use super::*;
use crate::scene::GroundClass;
use crate::scene::test_maps::straight_road;

/// The model's input camera of a 1600x900 rig camera.
fn model_camera(c: &Camera) -> Camera {
    let s = PreprocessSpec::EDGE_1600X900;
    c.cropped_resized(s.crop_x, s.crop_y, s.crop_w, s.crop_h, s.out_w, s.out_h)
}

fn model_rig() -> Rig {
    let rig = Rig::default_six();
    Rig {
        name: rig.name.clone(),
        cameras: rig.cameras.iter().map(model_camera).collect(),
    }
}

fn maps_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../runtime/map/maps")
}

/// The two bundled maps, loaded and built once for all tests.
fn bundled() -> &'static [(String, HdMap, Renderer)] {
    static MAPS: OnceLock<Vec<(String, HdMap, Renderer)>> = OnceLock::new();
    MAPS.get_or_init(|| {
        [
            "karlsruhe_fzi/mapping_example.osm",
            "tokyo_tier4/lanelet2_map.osm",
        ]
        .iter()
        .map(|rel| {
            let map = load_map(&maps_dir().join(rel), &LoadOptions::default())
                .expect("bundled map loads");
            let renderer = Renderer::new(&map);
            (
                rel.split('/').next().unwrap_or(rel).to_string(),
                map,
                renderer,
            )
        })
        .collect()
    })
}

/// The centre line of a lanelet (pairs of bound points by relative arc length).
fn centre_line(left: &[Point2<f64>], right: &[Point2<f64>], n: usize) -> Vec<Point2<f64>> {
    let at = |p: &[Point2<f64>], f: f64| {
        let total: f64 = p.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        let mut rest = f * total;
        for w in p.windows(2) {
            let l = (w[1] - w[0]).norm();
            if rest <= l && l > 0.0 {
                return w[0] + (w[1] - w[0]) * (rest / l);
            }
            rest -= l;
        }
        p[p.len() - 1]
    };
    (0..=n)
        .map(|k| {
            Point2::from(
                (at(left, k as f64 / n as f64).coords + at(right, k as f64 / n as f64).coords)
                    * 0.5,
            )
        })
        .collect()
}

/// `count` on-road poses: the middles of road lanelets longer than 12 m and wider than 2.8 m,
/// spread evenly over the
/// map's lanelet list, heading along them.
fn road_poses(map: &HdMap, count: usize) -> Vec<Isometry2<f64>> {
    let all: Vec<Isometry2<f64>> = map
        .lanelets
        .iter()
        .filter(|l| l.kind == LaneletKind::Road && l.left.len() >= 2 && l.right.len() >= 2)
        .filter_map(|l| {
            let c = centre_line(&l.left, &l.right, 20);
            let length: f64 = c.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
            // Car lanes only (bicycle lanes are road lanelets too, often beside a wall).
            let width = (l.left[l.left.len() / 2] - l.right[l.right.len() / 2]).norm();
            (length > 12.0 && width > 2.8).then(|| {
                let (a, b) = (c[9], c[11]);
                let d = b - a;
                Isometry2::new(c[10].coords, d.y.atan2(d.x))
            })
        })
        .collect();
    (0..count)
        .filter_map(|i| all.get(i * all.len() / count.max(1)).copied())
        .collect()
}

/// Of 40 on-road poses, the one with the most paint on the ground 4-30 m ahead.
fn busiest_pose(map: &HdMap, renderer: &Renderer) -> Isometry2<f64> {
    let paint = |pose: &Isometry2<f64>| {
        let mut n = 0;
        for i in 0..52 {
            for j in 0..33 {
                let p = pose * Point2::new(4.0 + i as f64 * 0.5, -8.0 + j as f64 * 0.5);
                n += renderer.scene().ground_class(p).is_paint() as usize;
            }
        }
        n
    };
    road_poses(map, 40).into_iter().max_by_key(paint).unwrap()
}

fn to_vehicle(pose: &Isometry2<f64>, p: &Point2<f64>) -> Point3<f64> {
    let v = pose.inverse_transform_point(p);
    Point3::new(v.x, v.y, 0.0)
}

/// The map-frame ground point of a pixel centre.
fn pixel_ground(cam: &Camera, pose: &Isometry2<f64>, px: &Point2<f64>) -> Option<Point2<f64>> {
    let g = cam.pixel_to_ground(px, 0.0)?;
    Some(pose * Point2::new(g.x, g.y))
}

#[test]
fn same_seed_same_bytes_on_one_and_two_threads() {
    let renderer = Renderer::new(&straight_road());
    let rig = model_rig();
    let pose = Isometry2::new(Vector2::new(30.0, -1.75), 0.05);
    let look = Look::sample(5);
    let rig = look.jitter_rig(&rig);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let a = one
        .install(|| renderer.render_rig(&rig, &pose, &look, true))
        .unwrap();
    let b = two
        .install(|| renderer.render_rig(&rig, &pose, &look, true))
        .unwrap();
    let c = renderer.render_rig(&rig, &pose, &look, true).unwrap();
    assert_eq!(a, b);
    assert_eq!(a, c);
    let other = renderer
        .render_rig(&rig, &pose, &Look::sample(6), false)
        .unwrap();
    assert_ne!(a[1].rgb8, other[1].rgb8, "another seed, another image");
}

#[test]
fn render_camera_rejects_bad_buffers_poses_and_options() {
    let renderer = Renderer::new(&straight_road());
    let cam = model_camera(&Rig::default_six().cameras[1]);
    let pose = Isometry2::identity();
    let mut rgb = vec![0u8; 10];
    let err = renderer
        .render_camera(&cam, &pose, &Look::plain(), 0, &mut rgb, None)
        .unwrap_err();
    assert!(
        matches!(
            err,
            RenderError::BufferSize {
                buffer: "rgb",
                expected: 122880,
                got: 10,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("CAM_FRONT"), "{err}");
    let mut rgb = vec![0u8; 320 * 128 * 3];
    let mut class = vec![0u8; 5];
    let err = renderer
        .render_camera(&cam, &pose, &Look::plain(), 0, &mut rgb, Some(&mut class))
        .unwrap_err();
    assert!(
        matches!(
            err,
            RenderError::BufferSize {
                buffer: "class",
                ..
            }
        ),
        "{err}"
    );
    let bad_pose = Isometry2::new(Vector2::new(f64::NAN, 0.0), 0.0);
    assert!(matches!(
        renderer.render_camera(&cam, &bad_pose, &Look::plain(), 0, &mut rgb, None),
        Err(RenderError::BadPose { .. })
    ));
    let mut zero = cam.clone();
    zero.width = 0;
    let err = renderer
        .render_camera(&zero, &pose, &Look::plain(), 0, &mut rgb, None)
        .unwrap_err();
    assert!(
        matches!(err, RenderError::BadCamera { .. }) && err.to_string().contains("CAM_FRONT"),
        "{err}"
    );
    assert!(matches!(
        Renderer::with_options(&straight_road(), RenderOptions { supersample: 0 }),
        Err(RenderError::BadSupersample(0))
    ));
    let rig = model_rig();
    let mut out = vec![CameraImage::for_camera(&rig.cameras[0], false)];
    assert!(matches!(
        renderer.render_rig_into(&rig, &pose, &Look::plain(), &mut out),
        Err(RenderError::OutputCount {
            cameras: 6,
            outputs: 1,
            ..
        })
    ));
}

/// For each pose and camera, projects marking points (every 0.5 m along dividers and stop
/// lines) and lanelet centre points with the camera model and checks the class image there.
/// A marking point counts if the ground point of its pixel's centre still lies on the marking
/// (the pixel is not wider than the paint there); its pixel must then say that marking, unless
/// an upright (pole, barrier) stands in front. Lanelet centres must show what the scene holds
/// at their pixel centre, and at least 95 % of them road or paint on it.
fn check_markings(
    renderer: &Renderer,
    map: &HdMap,
    poses: &[Isometry2<f64>],
    k: u32,
) -> (usize, usize, usize) {
    let mut r = renderer.clone();
    r.set_options(RenderOptions { supersample: k }).unwrap();
    let rig = model_rig();
    let scene = r.scene();
    let (mut checked, mut occluded, mut road_checked, mut road_ok) = (0, 0, 0, 0);
    for pose in poses {
        let images = r.render_rig(&rig, pose, &Look::plain(), true).unwrap();
        for (cam, img) in rig.cameras.iter().zip(&images) {
            let pixel_of = |p: &Point2<f64>, max_m: f64| -> Option<(u32, u32, Point2<f64>)> {
                let v = to_vehicle(pose, p);
                if v.coords.xy().norm() > max_m {
                    return None;
                }
                let px = cam.project_vehicle(&v)?;
                if !cam.contains(&px) {
                    return None;
                }
                let (x, y) = (px.x.round(), px.y.round());
                let q = pixel_ground(cam, pose, &Point2::new(x, y))?;
                Some((x as u32, y as u32, q))
            };
            for e in &map.elements {
                let class = match e.class {
                    ElementClass::Divider => GroundClass::LaneMarking,
                    ElementClass::StopLine => GroundClass::StopLine,
                    _ => continue,
                };
                for part in &e.parts {
                    for w in part.windows(2) {
                        let n = ((w[1] - w[0]).norm() / 0.5).ceil().max(1.0) as usize;
                        for i in 0..n {
                            let p = w[0] + (w[1] - w[0]) * ((i as f64 + 0.5) / n as f64);
                            let Some((x, y, q)) = pixel_of(&p, 20.0) else {
                                continue;
                            };
                            if scene.ground_class(q) != class {
                                continue;
                            }
                            let got = img.class_at(x, y).unwrap();
                            if matches!(
                                got,
                                PixelClass::Pole | PixelClass::Barrier | PixelClass::Vehicle
                            ) {
                                occluded += 1;
                                continue;
                            }
                            assert_eq!(
                                got,
                                PixelClass::from(class),
                                "{} pose {pose:?} element {} at {p} -> pixel {x},{y}",
                                cam.name,
                                e.id
                            );
                            checked += 1;
                        }
                    }
                }
            }
            let is_road = |c: PixelClass| {
                matches!(
                    c,
                    PixelClass::Road
                        | PixelClass::LaneMarking
                        | PixelClass::StopLine
                        | PixelClass::Crossing
                )
            };
            for l in map
                .lanelets
                .iter()
                .filter(|l| l.kind == LaneletKind::Road && l.left.len() >= 2 && l.right.len() >= 2)
            {
                let length: f64 = l.left.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
                let centre = centre_line(
                    &l.left,
                    &l.right,
                    ((length / 2.0).ceil() as usize).clamp(2, 200),
                );
                for p in &centre[1..centre.len() - 1] {
                    let Some((x, y, q)) = pixel_of(p, 20.0) else {
                        continue;
                    };
                    let got = img.class_at(x, y).unwrap();
                    if matches!(
                        got,
                        PixelClass::Pole | PixelClass::Barrier | PixelClass::Vehicle
                    ) {
                        continue;
                    }
                    assert_eq!(
                        got,
                        PixelClass::from(scene.ground_class(q)),
                        "{} lanelet {} centre {p}",
                        cam.name,
                        l.id
                    );
                    road_checked += 1;
                    road_ok += is_road(got) as usize;
                }
            }
        }
    }
    assert!(
        road_ok * 100 >= road_checked * 95,
        "only {road_ok} of {road_checked} lanelet centres look like road"
    );
    (checked, occluded, road_checked)
}

#[test]
fn markings_land_where_the_rig_projects_them_on_a_hand_built_road() {
    let map = straight_road();
    let renderer = Renderer::new(&map);
    let poses = [
        Isometry2::new(Vector2::new(38.0, -1.75), 0.0),
        Isometry2::new(Vector2::new(60.0, 1.75), std::f64::consts::PI - 0.1),
    ];
    for k in [1, 2, 3] {
        let (checked, occluded, road) = check_markings(&renderer, &map, &poses, k);
        assert!(
            checked > 40 && road > 20,
            "k {k}: {checked} marking points, {occluded} occluded, {road} road"
        );
    }
}

#[test]
fn markings_land_where_the_rig_projects_them_on_both_bundled_maps() {
    for (name, map, renderer) in bundled() {
        let poses = road_poses(map, 4);
        assert_eq!(poses.len(), 4, "{name}");
        let (checked, occluded, road) = check_markings(renderer, map, &poses, 1);
        eprintln!(
            "{name}: {checked} marking points agree, {occluded} occluded, {road} lanelet centres"
        );
        assert!(
            checked >= 40,
            "{name}: only {checked} marking points checked ({occluded} occluded)"
        );
        assert!(
            occluded * 5 <= checked,
            "{name}: {occluded} of {checked} occluded"
        );
        assert!(road >= 30, "{name}: {road} lanelet centres");
    }
}

#[test]
fn horizon_is_level_in_the_front_camera_and_the_back_camera_sees_the_road_behind() {
    // A 2 km square of road: no blocks near, the ground reaches the horizon.
    let mut map = crate::scene::test_maps::empty_map();
    let sq = |x: f64, y: f64| Point2::new(x, y);
    map.lanelets.push(crate::scene::test_maps::lanelet(
        1,
        LaneletKind::Road,
        vec![sq(-1000.0, 1000.0), sq(1000.0, 1000.0)],
        vec![sq(-1000.0, -1000.0), sq(1000.0, -1000.0)],
    ));
    let renderer = Renderer::with_options(&map, RenderOptions { supersample: 1 }).unwrap();
    let rig = model_rig();
    let pose = Isometry2::new(Vector2::new(3.0, -2.0), 0.4);
    let images = renderer
        .render_rig(&rig, &pose, &Look::plain(), true)
        .unwrap();
    let front = &images[1];
    let cam = &rig.cameras[1];
    let rows: Vec<u32> = (0..front.width)
        .map(|x| {
            (0..front.height)
                .find(|&y| front.class_at(x, y) != Some(PixelClass::Sky))
                .unwrap_or(front.height)
        })
        .collect();
    let (lo, hi) = (*rows.iter().min().unwrap(), *rows.iter().max().unwrap());
    assert!(hi - lo <= 1, "horizon rows {lo}..{hi}");
    // Where the camera model puts the horizon: the row of a far point straight ahead.
    let far = cam.vehicle_from_camera * Point3::new(0.0, 0.0, 0.0)
        + cam.vehicle_from_camera.rotation * nalgebra::Vector3::new(0.0, 0.0, 1.0e6);
    let horizon = cam
        .project_vehicle(&Point3::new(
            far.x,
            far.y,
            cam.vehicle_from_camera.translation.z,
        ))
        .unwrap();
    assert!(
        (lo as f64 - horizon.y).abs() <= 1.0,
        "horizon row {lo} vs model {}",
        horizon.y
    );
    // The back camera's lower middle sees road behind the vehicle.
    let back = &images[4];
    assert_eq!(back.name, "CAM_BACK");
    for x in [100, 160, 220] {
        assert_eq!(back.class_at(x, back.height - 10), Some(PixelClass::Road));
        assert_eq!(back.class_at(x, 2), Some(PixelClass::Sky));
    }
}

/// Per-byte comparison of two RGB images: mean and 99th percentile absolute difference.
fn diff_stats(a: &[u8], b: &[u8]) -> (f64, u8) {
    let mut d: Vec<u8> = a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).collect();
    let mean = d.iter().map(|&v| v as f64).sum::<f64>() / d.len() as f64;
    d.sort_unstable();
    (mean, d[(d.len() * 99) / 100])
}

/// The cheap path (direct 320x128 render, supersampled) against the reference (native
/// 1600x900 render at one ray per pixel, then `Resizer` with `EDGE_1600X900`), with plain
/// light but textured surfaces, at the Karlsruhe pose with the most paint ahead; cameras in
/// order until two with markings have been compared. Asserted: mean <= 2 grey levels and 99th
/// percentile <= 25 per camera, and marking classes agreeing on >= 99 % of the pixels where
/// either render says marking (the printed line gives the measured values).
#[test]
fn cheap_path_matches_native_render_and_resize() {
    let (_, map, renderer) = &bundled()[0];
    let pose = busiest_pose(map, renderer);
    let mut look = Look::plain();
    look.texture_contrast = 0.1;
    let native = {
        let mut r = renderer.clone();
        r.set_options(RenderOptions { supersample: 1 }).unwrap();
        r
    };
    let rig = Rig::default_six();
    let spec = PreprocessSpec::EDGE_1600X900;
    let resizer = Resizer::new(spec, 1600, 900).unwrap();
    let mut with_markings = 0;
    for cam_index in [1usize, 2, 0, 4, 3, 5] {
        if with_markings == 2 {
            break;
        }
        let cam = &rig.cameras[cam_index];
        let mut full = vec![0u8; 1600 * 900 * 3];
        let mut full_class = vec![0u8; 1600 * 900];
        native
            .render_camera(
                cam,
                &pose,
                &look,
                cam_index,
                &mut full,
                Some(&mut full_class),
            )
            .unwrap();
        let mut reference = vec![0u8; 320 * 128 * 3];
        resizer.run(&full, &mut reference).unwrap();
        let small = model_camera(cam);
        let mut cheap = vec![0u8; 320 * 128 * 3];
        let mut cheap_class = vec![0u8; 320 * 128];
        renderer
            .render_camera(
                &small,
                &pose,
                &look,
                cam_index,
                &mut cheap,
                Some(&mut cheap_class),
            )
            .unwrap();
        let (mean, p99) = diff_stats(&cheap, &reference);
        let mut uniform = renderer.clone();
        uniform.refine_all = true;
        let mut all = vec![0u8; 320 * 128 * 3];
        uniform
            .render_camera(&small, &pose, &look, cam_index, &mut all, None)
            .unwrap();
        let (umean, up99) = diff_stats(&all, &reference);
        eprintln!(
            "uniform {}x{} everywhere {}: mean {umean:.3}, p99 {up99}",
            renderer.options().supersample,
            renderer.options().supersample,
            cam.name
        );
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/render-check");
        if std::fs::create_dir_all(&dir).is_ok() {
            let save = |tag: &str, rgb: &[u8]| {
                let img = CameraImage {
                    name: cam.name.clone(),
                    width: 320,
                    height: 128,
                    rgb8: rgb.to_vec(),
                    class: None,
                };
                img.save_png(&dir.join(format!("cheap_path_{}_{tag}.png", cam.name)))
                    .unwrap();
            };
            save("direct", &cheap);
            save("native_resized", &reference);
        }
        // Model pixel (x, y) is centred on native pixel (5x + 2, 260 + 5y + 2).
        let (mut either, mut agree) = (0usize, 0usize);
        for y in 0..128usize {
            for x in 0..320usize {
                let a = cheap_class[y * 320 + x];
                let b = full_class[(260 + 5 * y + 2) * 1600 + 5 * x + 2];
                let is_mark = |c: u8| {
                    PixelClass::from_code(c)
                        .and_then(PixelClass::ground)
                        .is_some_and(GroundClass::is_paint)
                };
                if is_mark(a) || is_mark(b) {
                    either += 1;
                    agree += (a == b) as usize;
                }
            }
        }
        let agreement = agree as f64 / either.max(1) as f64;
        eprintln!(
            "cheap path {}: mean |d| {mean:.3}, p99 {p99}, marking agreement {agreement:.4} of {either}",
            cam.name
        );
        assert!(
            mean <= 2.0 && p99 <= 25,
            "{}: mean {mean:.3} p99 {p99}",
            cam.name
        );
        if either > 50 {
            with_markings += 1;
            assert!(
                agreement >= 0.99,
                "{}: marking agreement {agreement:.4}",
                cam.name
            );
        }
    }
    assert_eq!(
        with_markings, 2,
        "too few cameras with markings for the comparison to mean anything"
    );
}

/// Writes the render-check images: each bundled map at its on-road pose with the most paint
/// ahead, six model-resolution
/// cameras as a 3x2 mosaic (plain and sampled looks), and the native front camera.
#[test]
fn render_check_images() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/render-check");
    std::fs::create_dir_all(&dir).unwrap();
    for (name, map, renderer) in bundled() {
        let pose = busiest_pose(map, renderer);
        for (tag, look) in [
            ("plain", Look::plain()),
            ("look2", Look::sample(2)),
            ("look9", Look::sample(9)),
        ] {
            let rig = look.jitter_rig(&model_rig());
            let images = renderer.render_rig(&rig, &pose, &look, false).unwrap();
            let mosaic = mosaic(&images);
            mosaic
                .save_png(&dir.join(format!("{name}_{tag}_rig.png")))
                .unwrap();
        }
        let front = &Rig::default_six().cameras[1];
        let mut img = CameraImage::for_camera(front, false);
        let mut r = renderer.clone();
        r.set_options(RenderOptions { supersample: 1 }).unwrap();
        r.render_camera(front, &pose, &Look::plain(), 1, &mut img.rgb8, None)
            .unwrap();
        img.save_png(&dir.join(format!("{name}_plain_front_native.png")))
            .unwrap();
        let look = Look::sample(2);
        r.render_camera(
            &look.jitter_rig(&Rig::default_six()).cameras[1],
            &pose,
            &look,
            1,
            &mut img.rgb8,
            None,
        )
        .unwrap();
        img.save_png(&dir.join(format!("{name}_look2_front_native.png")))
            .unwrap();
    }
}

/// Six images in the rig's order as a 3x2 mosaic (front row: FL, F, FR; back row: BL, B, BR).
fn mosaic(images: &[CameraImage]) -> CameraImage {
    let (w, h) = (images[0].width as usize, images[0].height as usize);
    let mut out = CameraImage {
        name: "mosaic".into(),
        width: (3 * w) as u32,
        height: (2 * h) as u32,
        rgb8: vec![0; 6 * w * h * 3],
        class: None,
    };
    for (i, img) in images.iter().enumerate() {
        let (ox, oy) = ((i % 3) * w, (i / 3) * h);
        for y in 0..h {
            let src = &img.rgb8[y * w * 3..(y + 1) * w * 3];
            let dst = ((oy + y) * 3 * w + ox) * 3;
            out.rgb8[dst..dst + w * 3].copy_from_slice(src);
        }
    }
    out
}

#[test]
fn every_crossing_polygon_of_the_bundled_maps_is_painted() {
    for (name, map, renderer) in bundled() {
        for e in map
            .elements
            .iter()
            .filter(|e| e.class == ElementClass::Crossing && e.shape == MapShape::Polygon)
        {
            let ring = &e.parts[0];
            let (mut lo, mut hi) = (ring[0], ring[0]);
            for p in ring {
                lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
                hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
            }
            let mut painted = 0;
            for i in 0..40 {
                for j in 0..40 {
                    let p = Point2::new(
                        lo.x + (hi.x - lo.x) * (i as f64 + 0.5) / 40.0,
                        lo.y + (hi.y - lo.y) * (j as f64 + 0.5) / 40.0,
                    );
                    painted += (renderer.scene().ground_class(p) == GroundClass::Crossing) as usize;
                }
            }
            assert!(
                painted > 50,
                "{name}: crossing {} has {painted} painted samples",
                e.id
            );
        }
    }
}
