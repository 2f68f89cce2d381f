//! Catches a regression in the cost of synthetic training data: one training sample is six
//! cameras rendered directly at the model's 320x128 input resolution (supersampled, as the
//! dataset writer does), on one core, at the Karlsruhe pose with the most paint ahead. The
//! budget is 60 ms per sample; a lost spatial index (every ground item tested per ray), an
//! allocation or a ray undistortion per sample, or a supersampling factor raised by mistake all
//! show up as a jump of the median. The native 1600x900 front camera (one ray per pixel) is
//! there for reference: what rendering at full size and resizing would cost per camera.
//!
//! Run on one core: `taskset -c 0 cargo bench -p bevloc-benches --bench render`.

use std::hint::black_box;
use std::path::Path;

use bevloc_calib::{Camera, Rig};
use bevloc_map::{HdMap, LaneletKind, LoadOptions, load_map};
use bevloc_preprocess::PreprocessSpec;
use bevloc_sim::{CameraImage, Look, RenderOptions, Renderer, Scene};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry2, Point2};

const KARLSRUHE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../runtime/map/maps/karlsruhe_fzi/mapping_example.osm"
);

/// The middle of each road lanelet, heading along it; then the one with the most paint on
/// the ground 4-30 m ahead.
fn busiest_pose(map: &HdMap, scene: &Scene) -> Isometry2<f64> {
    let poses = map
        .lanelets
        .iter()
        .filter(|l| l.kind == LaneletKind::Road)
        .filter_map(|l| {
            let (a, b) = (
                l.left.get(l.left.len() / 2)?,
                l.right.get(l.right.len() / 2)?,
            );
            let (a1, b1) = (l.left.last()?, l.right.last()?);
            let c = Point2::from((a.coords + b.coords) * 0.5);
            let e = Point2::from((a1.coords + b1.coords) * 0.5);
            let d = e - c;
            (d.norm() > 3.0).then(|| Isometry2::new(c.coords, d.y.atan2(d.x)))
        });
    let paint = |pose: &Isometry2<f64>| {
        let mut n = 0;
        for i in 0..52 {
            for j in 0..33 {
                let p = pose * Point2::new(4.0 + i as f64 * 0.5, -8.0 + j as f64 * 0.5);
                n += scene.ground_class(p).is_paint() as usize;
            }
        }
        n
    };
    poses
        .max_by_key(paint)
        .expect("the Karlsruhe map has road lanelets")
}

fn model_camera(c: &Camera) -> Camera {
    let s = PreprocessSpec::EDGE_1600X900;
    c.cropped_resized(s.crop_x, s.crop_y, s.crop_w, s.crop_h, s.out_w, s.out_h)
}

fn bench_render(c: &mut Criterion) {
    let map = load_map(Path::new(KARLSRUHE), &LoadOptions::default()).expect("bundled map loads");
    let renderer = Renderer::new(&map);
    let pose = busiest_pose(&map, renderer.scene());
    let look = Look::sample(7);
    let native_rig = Rig::default_six();
    let rig = look.jitter_rig(&Rig {
        name: native_rig.name.clone(),
        cameras: native_rig.cameras.iter().map(model_camera).collect(),
    });
    let k = renderer.options().supersample;

    let mut images: Vec<CameraImage> = rig
        .cameras
        .iter()
        .map(|c| CameraImage::for_camera(c, false))
        .collect();
    c.bench_function(&format!("training_sample_6x320x128_k{k}_one_core"), |b| {
        b.iter(|| {
            // One camera after another on this thread: the one-core cost of a sample.
            for (i, (cam, img)) in rig.cameras.iter().zip(images.iter_mut()).enumerate() {
                renderer
                    .render_camera(cam, &pose, &look, i, &mut img.rgb8, None)
                    .expect("valid inputs");
            }
            black_box(&images);
        })
    });

    let mut classes: Vec<CameraImage> = rig
        .cameras
        .iter()
        .map(|c| CameraImage::for_camera(c, true))
        .collect();
    c.bench_function(
        &format!("training_sample_6x320x128_k{k}_with_class_one_core"),
        |b| {
            b.iter(|| {
                for (i, (cam, img)) in rig.cameras.iter().zip(classes.iter_mut()).enumerate() {
                    renderer
                        .render_camera(
                            cam,
                            &pose,
                            &look,
                            i,
                            &mut img.rgb8,
                            img.class.as_deref_mut(),
                        )
                        .expect("valid inputs");
                }
                black_box(&classes);
            })
        },
    );

    let mut native = renderer.clone();
    native
        .set_options(RenderOptions { supersample: 1 })
        .expect("1 is a valid supersample");
    let front = &look.jitter_rig(&native_rig).cameras[1];
    let mut img = CameraImage::for_camera(front, false);
    let mut group = c.benchmark_group("reference");
    group.sample_size(10);
    group.bench_function("native_front_1600x900_k1", |b| {
        b.iter(|| {
            native
                .render_camera(front, &pose, &look, 1, &mut img.rgb8, None)
                .expect("valid inputs");
            black_box(&img);
        })
    });
    group.bench_function("scene_build_karlsruhe", |b| {
        b.iter(|| black_box(Scene::new(&map)))
    });
    group.finish();
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
