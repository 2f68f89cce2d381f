//! `bevloc-host render`: files and sizes, and poses that must be refused.

mod common;

use common::{host, karlsruhe, s, text, tokyo};

fn png_size(path: &std::path::Path) -> (u32, u32) {
    image::image_dimensions(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn render_auto_pose_at_model_res_writes_one_png_per_camera_and_a_topdown() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("render");
    let run = host(&[
        "render",
        "--map",
        s(&tokyo()),
        "--pose",
        "auto",
        "--seed",
        "4",
        "--model-res",
        "--out",
        s(&out),
    ]);
    let (stdout, stderr) = text(&run);
    assert!(run.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("one JSON object");
    assert!(v["pose"]["yaw_deg"].as_f64().unwrap().abs() <= 180.0);
    assert!(v["lanelet_id"].as_i64().is_some());
    for cam in [
        "CAM_FRONT_LEFT",
        "CAM_FRONT",
        "CAM_FRONT_RIGHT",
        "CAM_BACK_LEFT",
        "CAM_BACK",
        "CAM_BACK_RIGHT",
    ] {
        assert_eq!(
            png_size(&out.join(format!("{cam}.png"))),
            (320, 128),
            "{cam}"
        );
    }
    assert_eq!(png_size(&out.join("topdown.png")), (300, 600));
    assert_eq!(v["files"].as_array().unwrap().len(), 7);

    // The same seed gives the same pose and the same pixels.
    let out2 = dir.path().join("again");
    let again = host(&[
        "render",
        "--map",
        s(&tokyo()),
        "--pose",
        "auto",
        "--seed",
        "4",
        "--model-res",
        "--out",
        s(&out2),
    ]);
    assert!(again.status.success());
    let v2: serde_json::Value = serde_json::from_str(&text(&again).0).unwrap();
    assert_eq!(v["pose"], v2["pose"]);
    let read = |p: std::path::PathBuf| std::fs::read(p).unwrap();
    assert_eq!(
        read(out.join("CAM_FRONT.png")),
        read(out2.join("CAM_FRONT.png"))
    );
}

#[test]
fn render_native_at_a_given_pose_reports_yaw_in_degrees() {
    // The one native 1600x900 x 6 render of the debug tests.
    let dir = tempfile::tempdir().unwrap();
    let (x, y) = lanelet_point(&tokyo());
    let pose = format!("{x},{y},90");
    let run = host(&[
        "render",
        "--map",
        s(&tokyo()),
        "--pose",
        &pose,
        "--out",
        s(dir.path()),
    ]);
    let (stdout, stderr) = text(&run);
    assert!(run.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert!(
        (v["pose"]["yaw_deg"].as_f64().unwrap() - 90.0).abs() < 1e-9,
        "{v}"
    );
    assert_eq!(png_size(&dir.path().join("CAM_BACK.png")), (1600, 900));
    assert_eq!(png_size(&dir.path().join("topdown.png")), (300, 600));
}

/// A point on the map: the first node of the first lanelet's left bound, from `render auto`.
fn lanelet_point(map: &std::path::Path) -> (f64, f64) {
    let dir = tempfile::tempdir().unwrap();
    let run = host(&[
        "render",
        "--map",
        s(map),
        "--pose",
        "auto",
        "--model-res",
        "--out",
        s(dir.path()),
    ]);
    let v: serde_json::Value = serde_json::from_str(&text(&run).0).unwrap();
    (
        v["pose"]["x_m"].as_f64().unwrap(),
        v["pose"]["y_m"].as_f64().unwrap(),
    )
}

#[test]
fn nan_and_far_off_map_poses_are_refused_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    for pose in ["nan,0,0", "0,inf,0", "1,2"] {
        let run = host(&[
            "render",
            "--map",
            s(&karlsruhe()),
            "--pose",
            pose,
            "--out",
            s(&out),
        ]);
        let (_, stderr) = text(&run);
        assert_eq!(run.status.code(), Some(2), "{pose}: {stderr}");
        assert!(stderr.contains("--pose"), "{pose}: {stderr}");
    }
    let run = host(&[
        "render",
        "--map",
        s(&karlsruhe()),
        "--pose",
        "10000,-10000,0",
        "--out",
        s(&out),
    ]);
    let (_, stderr) = text(&run);
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("outside the map"), "{stderr}");
    assert!(stderr.contains("10000.00"), "names the pose: {stderr}");
    assert!(!out.exists(), "nothing is written for a refused pose");
}

#[test]
fn unwritable_render_output_names_the_folder() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plain-file");
    std::fs::write(&file, b"not a folder").unwrap();
    let out = file.join("render");
    let run = host(&[
        "render",
        "--map",
        s(&tokyo()),
        "--pose",
        "auto",
        "--model-res",
        "--out",
        s(&out),
    ]);
    let (_, stderr) = text(&run);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains(s(&out)), "{stderr}");
}
