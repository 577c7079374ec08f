//! The navigator's VO covariance against its error, per solve: every frame pair of
//! rendered flights (the scenario's camera, frames rendered at the true poses),
//! associated by the scenario's front end and solved by the navigator's VO step
//! ([`vtrn::nav::vo_step::solve`]) twice: the terrain solve (DEM depths cast from the
//! true position, a 1 m² position covariance) and the plane solve (no altitude: the
//! altimeter's true range). Attitudes: the true ones, or AHRS readings with
//! `--ahrs-sigma-deg` of noise told to the VO (`--told-sigma-deg`, default the same).
//! Prints, per solve, the pairs solved and the mean NEES of the horizontal step error
//! against the reported covariance (2 is consistent).
//!
//!   cargo run --release --example nav_vo_nees -- SCENARIO [--seeds N] [--frames K]
//!       [--ahrs-sigma-deg S] [--told-sigma-deg T] [--track-floor-px F]
//!       [--plane-scale-sigma P]   (the covariance floors, default the navigator's)

use nalgebra::{Matrix2, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vtrn::nav::vo_step::{solve, PairContext};
use vtrn::sim::flight::{ahrs_reading, run_seed};
use vtrn::sim::plan::{nav_options, FlightPlan};
use vtrn::sim::scenario::{FrameModel, Scenario};
use vtrn::vision::frontend::{associate, Frame};
use vtrn::vision::pair::undistorted;

fn arg(args: &[String], name: &str) -> Option<f64> {
    let i = args.iter().position(|a| a == name)?;
    args.get(i + 1)?.parse().ok()
}

fn main() -> vtrn::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .first()
        .cloned()
        .unwrap_or("scenarios/paper-rough-render.toml".into());
    let seeds = arg(&args, "--seeds").unwrap_or(3.0) as u64;
    let frames = arg(&args, "--frames").map(|f| f as usize);
    let sigma = arg(&args, "--ahrs-sigma-deg").unwrap_or(0.0);
    let told = arg(&args, "--told-sigma-deg").unwrap_or(sigma);
    let floor =
        arg(&args, "--track-floor-px").unwrap_or(vtrn::nav::vo_step::DEFAULT_TRACK_FLOOR_PX);
    let plane_sigma =
        arg(&args, "--plane-scale-sigma").unwrap_or(vtrn::nav::vo_step::DEFAULT_PLANE_SCALE_SIGMA);
    let mut scn = Scenario::load(std::path::Path::new(&path))?;
    scn.camera.model = FrameModel::Render;
    if let Some(k) = frames {
        scn.trajectory.duration_s = (k - 1) as f64 / scn.camera.rate_hz;
    }
    let terrain = scn.terrain()?;
    let plan = FlightPlan::new(&scn, &terrain)?;
    let cam = plan.render.as_ref().expect("rendered");
    let mut opts = nav_options(&scn);
    opts.ahrs_sigma_deg = told;
    let mut vo = opts.vo_options();
    vo.altimeter_sigma_m = scn.altimeter.sigma_m;
    let mut stats = [(0usize, 0.0f64, Vec::new()), (0, 0.0, Vec::new())];
    for seed in 1..=seeds {
        let noise = vtrn::sim::flight::frame_noise_seed(run_seed(seed, 0));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let att: Vec<_> = cam
            .poses
            .iter()
            .map(|p| ahrs_reading(&p.r_map_from_cam, sigma.to_radians(), &mut rng))
            .collect();
        let mut prev = Frame::new(cam.renderer.render(&cam.poses[0], noise, 0), &opts.frontend);
        for k in 1..cam.poses.len() {
            let f = Frame::new(
                cam.renderer.render(&cam.poses[k], noise, k as u64),
                &opts.frontend,
            );
            let Ok(corr) = associate(&prev, &f, None, &opts.frontend) else {
                prev = f;
                continue;
            };
            let (p0, p1) = undistorted(&corr, &cam.model);
            let (a, b) = (cam.poses[k - 1].position, cam.poses[k].position);
            let truth = [b.x - a.x, b.y - a.y];
            let h = terrain.dem.height_at(a.x, a.y);
            for (i, with_alt) in [true, false].into_iter().enumerate() {
                let ctx = PairContext {
                    dem: &terrain.dem,
                    intrinsics: &cam.model.pinhole.intrinsics,
                    r_map_from_cam1: att[k - 1],
                    r_map_from_cam2: att[k],
                    position: [a.x, a.y],
                    position_cov: [[1.0, 0.0], [0.0, 1.0]],
                    altitude_m: with_alt.then_some(a.z),
                    altitude_sigma_m: 0.0,
                    track_floor_px: floor,
                    plane_scale_sigma: plane_sigma,
                    range_m: Some(a.z - h),
                };
                vo.estimate.ransac.as_mut().expect("MSAC").seed = k as u64;
                if let Ok(s) = solve(&p0, &p1, &ctx, &vo)? {
                    let e = Vector2::new(s.delta[0] - truth[0], s.delta[1] - truth[1]);
                    let c = Matrix2::new(s.cov[0][0], s.cov[0][1], s.cov[1][0], s.cov[1][1]);
                    let n = (e.transpose() * c.try_inverse().expect("SPD") * e)[(0, 0)];
                    stats[i].0 += 1;
                    stats[i].1 += n;
                    stats[i].2.push(e.norm());
                }
            }
            prev = f;
        }
    }
    for (name, (n, sum, mut err)) in ["terrain", "plane"].into_iter().zip(stats) {
        err.sort_by(f64::total_cmp);
        let med = err.get(err.len() / 2).copied().unwrap_or(f64::NAN);
        println!(
            "{path}: {name} solve, {n} pairs, AHRS {sigma}° (told {told}°), floors {floor} px / {plane_sigma}: mean VO NEES {:.2}, median step error {med:.3} m",
            sum / n.max(1) as f64
        );
    }
    Ok(())
}
