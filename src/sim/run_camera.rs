//! The rendered camera of one simulated run on its true track: the frame poses, the
//! renderer over the scenario's terrain, and the frames it sees (the frames a
//! `model = "render"` flight of that run sees).

use crate::error::Result;
use crate::sim::flight;
use crate::sim::frames::{encode_png, Renderer};
use crate::sim::scenario::{Scenario, Terrain};
use crate::vision::camera::CameraPose;
use crate::vision::image::Gray;

/// The rendered camera of one run (see the module docs).
#[derive(Debug)]
pub struct RunCamera {
    /// The true camera pose of every frame ([`flight::camera_poses`]).
    pub poses: Vec<CameraPose>,
    /// The scenario's camera over its terrain with the scenario's albedo texture
    /// ([`flight::renderer`], [`flight::texture`]).
    pub renderer: Renderer,
    /// The seed of the frames' sensor noise ([`flight::frame_noise_seed`]).
    pub noise_seed: u64,
}

impl RunCamera {
    /// The camera of the run seeded `run_seed` (a [`flight::run_seed`]) of `scn` over
    /// `terrain`.
    pub fn new(scn: &Scenario, terrain: &Terrain, run_seed: u64) -> Result<RunCamera> {
        let poses = flight::camera_poses(scn, terrain)?;
        let texture = flight::texture(scn, terrain)?;
        let renderer = flight::renderer(scn, terrain, &texture)?;
        Ok(RunCamera {
            poses,
            renderer,
            noise_seed: flight::frame_noise_seed(run_seed),
        })
    }

    /// Frame `k` (`k < poses.len()`): the view from `poses[k]` with frame k's noise.
    pub fn frame(&self, k: usize) -> Gray {
        self.renderer
            .render(&self.poses[k], self.noise_seed, k as u64)
    }

    /// Every frame, in order, as 8-bit grey PNG bytes.
    pub fn png_frames(&self) -> Vec<Vec<u8>> {
        (0..self.poses.len())
            .map(|k| encode_png(&self.frame(k)))
            .collect()
    }
}
