//! One 640 × 480 frame through the navigator, for instruction counts: the setup of
//! `benches/navigator.rs` (paper-rough-render run 0, frames 0 and 1 rendered, the
//! prior 78 m off the true start), then frame 1 pushed once. Under callgrind, collect
//! only the frame:
//!
//!   valgrind --tool=callgrind --toggle-collect='*push_frame*' \
//!       target/release/examples/nav_frame

use vtrn::nav::navigator::{NavOptions, Navigator};
use vtrn::pmf::backend::cpu::CpuBackend;
use vtrn::sim::flight::{frontend_options, run_seed};
use vtrn::sim::run_camera::RunCamera;
use vtrn::sim::scenario::Scenario;
use vtrn::vision::camera_file::CameraModel;

fn main() -> vtrn::Result<()> {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/paper-rough-render.toml");
    let mut scn = Scenario::load(&path)?;
    scn.trajectory.duration_s = 2.0;
    let terrain = scn.terrain()?;
    let cam = RunCamera::new(&scn, &terrain, run_seed(1, 0))?;
    let camera = CameraModel {
        pinhole: *cam.renderer.camera(),
        distortion: Default::default(),
        mount: Default::default(),
    };
    let opts = NavOptions {
        frontend: frontend_options(&scn),
        altimeter_sigma_m: scn.altimeter.sigma_m,
        ..NavOptions::default()
    };
    let p0 = cam.poses[0].position;
    let prior = scn.filter.prior.at([p0.x + 60.0, p0.y - 50.0]);
    let dem = terrain.dem.clone();
    let mut nav = Navigator::new(
        CpuBackend::new(),
        dem,
        scn.filter.tuning(),
        prior,
        camera,
        opts,
    )?;
    for k in 0..2 {
        let p = cam.poses[k].position;
        let t = k as f64;
        nav.push_attitude(t, cam.poses[k].r_map_from_cam)?;
        nav.push_altitude(t, p0.z)?;
        nav.push_altimeter(
            t,
            p.z - terrain.dem.height_at(p.x, p.y) + scn.altimeter.bias_m,
        )?;
        let step = nav.push_frame(t, cam.frame(k))?;
        println!(
            "frame {k}: {:?} {:?}",
            step.status,
            step.vo.map(|v| v.method)
        );
    }
    Ok(())
}
