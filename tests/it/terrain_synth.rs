//! Synthetic fBm terrain (`terrain::synth`) and the shaded-relief renderer
//! (`terrain::render`).

use crate::common::{projected_dem, scratch};
use vtrn::terrain::render::{self, image_size, VOID_RGB};
use vtrn::terrain::synth::{self, generate, generate_with, FbmParams, Preset};
use vtrn::terrain::{Crs, Dem};
use vtrn::Error;

fn bits(d: &Dem) -> Vec<u32> {
    d.heights().iter().map(|h| h.to_bits()).collect()
}

/// FNV-1a over the heights' bits and the shape.
fn fingerprint(d: &Dem) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    let mut eat = |b: u8| {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    };
    for b in (d.rows() as u64)
        .to_le_bytes()
        .into_iter()
        .chain((d.cols() as u64).to_le_bytes())
    {
        eat(b);
    }
    for x in d.heights() {
        x.to_bits().to_le_bytes().into_iter().for_each(&mut eat);
    }
    h
}

fn is_invalid<T: std::fmt::Debug>(r: vtrn::Result<T>) -> bool {
    matches!(r, Err(Error::Invalid { .. }))
}

#[test]
fn same_seed_same_bits_other_seed_differs() {
    for preset in [Preset::Smooth, Preset::Rough] {
        let a = generate(preset, 5000.0, 4000.0, 90.0, 7).unwrap();
        let b = generate(preset, 5000.0, 4000.0, 90.0, 7).unwrap();
        assert_eq!(
            bits(&a),
            bits(&b),
            "{preset:?}: same seed must be bit-identical"
        );
        let c = generate(preset, 5000.0, 4000.0, 90.0, 8).unwrap();
        let differ = a
            .heights()
            .iter()
            .zip(c.heights())
            .filter(|(x, y)| x != y)
            .count();
        assert!(
            differ > a.heights().len() * 9 / 10,
            "{preset:?}: seeds 7 and 8 share {differ} posts"
        );
    }
}

#[test]
fn bit_identical_across_thread_counts() {
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| generate(Preset::Rough, 12_000.0, 9_000.0, 30.0, 99).unwrap())
    };
    let one = run(1);
    for threads in [2, 3, 8] {
        assert_eq!(bits(&one), bits(&run(threads)), "{threads} threads");
    }
}

/// A pinned fingerprint of one map: fails when a platform, a compiler or a dependency
/// update (rand_chacha, rand_distr, rustfft) changes any bit of the output.
#[test]
fn pinned_fingerprint() {
    let d = generate(Preset::Rough, 2000.0, 1500.0, 50.0, 42).unwrap();
    assert_eq!((d.rows(), d.cols()), (31, 41));
    let fp = fingerprint(&d);
    assert_eq!(
        fp, 0x5daf_c674_30ce_564b,
        "fingerprint of generate(Rough, 2000, 1500, 50, 42) changed: {fp:#018x}"
    );
}

#[test]
fn presets_meet_roughness_bands() {
    // (size m, cell m): the paper's 5 km × 5 km at ~3″ (90 m), and a bigger finer map.
    for (size, cell) in [(5000.0, 90.0), (10_000.0, 30.0)] {
        for seed in [1, 2, 3] {
            let s = generate(Preset::Smooth, size, size, cell, seed)
                .unwrap()
                .stats();
            eprintln!(
                "smooth {size} m / {cell} m seed {seed}: std {:.2} m, slope {:.2}°",
                s.std_m, s.mean_slope_deg
            );
            assert!((20.0..=60.0).contains(&s.std_m), "smooth std {}", s.std_m);
            assert!(s.mean_slope_deg <= 2.0, "smooth slope {}", s.mean_slope_deg);
            assert!(s.mean_slope_deg > 0.2, "smooth slope {}", s.mean_slope_deg);
            assert!((s.mean_m - 500.0).abs() < 0.01, "smooth mean {}", s.mean_m);
            assert_eq!(s.void_fraction, 0.0);

            let s = generate(Preset::Rough, size, size, cell, seed)
                .unwrap()
                .stats();
            eprintln!(
                "rough {size} m / {cell} m seed {seed}: std {:.2} m, slope {:.2}°",
                s.std_m, s.mean_slope_deg
            );
            assert!((200.0..=500.0).contains(&s.std_m), "rough std {}", s.std_m);
            assert!(s.mean_slope_deg >= 15.0, "rough slope {}", s.mean_slope_deg);
            assert!(s.mean_slope_deg <= 45.0, "rough slope {}", s.mean_slope_deg);
            assert!((s.mean_m - 1500.0).abs() < 0.1, "rough mean {}", s.mean_m);
        }
    }
}

#[test]
fn params_set_exact_std_and_mean() {
    let p = FbmParams {
        hurst: 0.5,
        rolloff_m: 3000.0,
        std_m: 123.0,
        base_m: -40.0,
    };
    let s = generate_with(&p, 3000.0, 2000.0, 25.0, 5).unwrap().stats();
    assert!((s.std_m - 123.0).abs() < 1e-3, "{}", s.std_m);
    assert!((s.mean_m + 40.0).abs() < 1e-3, "{}", s.mean_m);
    // Lower H, more short-wavelength relief: steeper at the same std.
    let smoother = FbmParams { hurst: 1.0, ..p };
    let s2 = generate_with(&smoother, 3000.0, 2000.0, 25.0, 5)
        .unwrap()
        .stats();
    assert!(
        s.mean_slope_deg > s2.mean_slope_deg * 1.3,
        "{} vs {}",
        s.mean_slope_deg,
        s2.mean_slope_deg
    );
}

#[test]
fn shape_and_georeference() {
    // 3 km east × 2 km north at 100 m: 31 columns, 21 rows.
    let d = generate(Preset::Smooth, 3000.0, 2000.0, 100.0, 3).unwrap();
    assert_eq!((d.rows(), d.cols()), (21, 31));
    assert_eq!(
        d.crs(),
        &Crs::Projected {
            epsg: None,
            description: "synthetic, local metres".into()
        }
    );
    assert_eq!(d.native_geometry(), (0.0, 2000.0, 100.0, 100.0));
    let g = d.map_grid();
    assert_eq!((g.x0, g.y0, g.dx, g.dy), (0.0, 2000.0, 100.0, 100.0));
    assert_eq!(d.map_extent(), (0.0, 3000.0, 0.0, 2000.0));
    assert_eq!(d.format, "synthetic smooth fBm seed 3");
    assert_eq!(d.vertical_datum, "synthetic");
    assert!(d.frame().is_none());
    // The lower-left post is at map (0, 0).
    assert_eq!(d.height_at(0.0, 0.0), d.post(20, 0) as f64);

    // Sizes that are not a multiple of the cell round to the nearest post.
    let d = generate(Preset::Rough, 1000.0, 1010.0, 30.0, 1).unwrap();
    assert_eq!((d.rows(), d.cols()), (35, 34));
    assert_eq!(d.native_geometry(), (0.0, 34.0 * 30.0, 30.0, 30.0));
    assert_eq!(d.format, "synthetic rough fBm seed 1");

    // The smallest map: 2×2 posts.
    let d = generate(Preset::Rough, 10.0, 10.0, 10.0, 0).unwrap();
    assert_eq!((d.rows(), d.cols()), (2, 2));
    assert!(d.heights().iter().all(|h| h.is_finite()));
}

#[test]
fn bad_inputs_rejected() {
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(
            is_invalid(generate(Preset::Smooth, bad, 1000.0, 30.0, 1)),
            "width {bad}"
        );
        assert!(
            is_invalid(generate(Preset::Smooth, 1000.0, bad, 30.0, 1)),
            "height {bad}"
        );
        assert!(
            is_invalid(generate(Preset::Smooth, 1000.0, 1000.0, bad, 1)),
            "cell {bad}"
        );
    }
    // Fewer than 2 posts on an axis.
    assert!(is_invalid(generate(Preset::Smooth, 1000.0, 40.0, 100.0, 1)));
    assert!(is_invalid(generate(Preset::Smooth, 4.0, 1000.0, 10.0, 1)));
    // More than 16384² posts: refused before anything is allocated.
    assert!(is_invalid(generate(Preset::Rough, 1e6, 1e6, 1.0, 1)));
    assert!(is_invalid(generate(
        Preset::Rough,
        16384.0,
        16384.0,
        1.0,
        1
    )));
    assert!(is_invalid(generate(Preset::Rough, 1e300, 1e300, 1e-300, 1)));

    let ok = Preset::Rough.params();
    assert!(ok.validate().is_ok() && Preset::Smooth.params().validate().is_ok());
    for p in [
        FbmParams { hurst: 0.0, ..ok },
        FbmParams { hurst: 2.5, ..ok },
        FbmParams {
            hurst: f64::NAN,
            ..ok
        },
        FbmParams {
            rolloff_m: 0.0,
            ..ok
        },
        FbmParams {
            rolloff_m: f64::INFINITY,
            ..ok
        },
        FbmParams { std_m: 0.0, ..ok },
        FbmParams { std_m: -5.0, ..ok },
        FbmParams {
            base_m: f64::NAN,
            ..ok
        },
        FbmParams { base_m: 1e9, ..ok },
    ] {
        assert!(
            is_invalid(generate_with(&p, 1000.0, 1000.0, 30.0, 1)),
            "{p:?}"
        );
    }
}

/// `dem` with the posts at `voids` (row, col) set to NaN.
fn with_voids(dem: &Dem, voids: &[(usize, usize)]) -> Dem {
    let mut h = dem.heights().to_vec();
    for &(r, c) in voids {
        h[r * dem.cols() + c] = f32::NAN;
    }
    let (x0, y0, dx, dy) = dem.native_geometry();
    let mut out = Dem::new(dem.rows(), dem.cols(), h, dem.crs().clone(), x0, y0, dx, dy).unwrap();
    out.format = dem.format.clone();
    out.vertical_datum = dem.vertical_datum.clone();
    out
}

#[test]
fn render_png_size_pixels_and_voids() {
    let dir = scratch("terrain_synth_render_png");
    let dem = generate(Preset::Rough, 6000.0, 4000.0, 50.0, 11).unwrap();
    let voids = [(0, 0), (10, 20), (40, 7), (80, 120), (50, 50), (50, 51)];
    let dem = with_voids(&dem, &voids);
    assert_eq!(image_size(&dem), (121, 81));
    let path = dir.join("relief.PNG");
    render::render(&dem, &path).unwrap();
    let fig = image::open(&path).unwrap().to_rgb8();
    // The PNG is a figure: the relief magnified to a readable size, a colour bar and a
    // scale bar beside and below it.
    let l = render::figure_layout(&dem);
    assert_eq!((fig.width(), fig.height()), (l.width, l.height));
    assert_eq!(l.scale, 6, "121 px magnified to at least 640");
    assert!(l.width > 121 * 6 && l.height > 81 * 6);
    // The relief, sampled back at the centre of each magnified pixel.
    let img = image::RgbImage::from_fn(121, 81, |x, y| {
        *fig.get_pixel(
            l.x0 + x * l.scale + l.scale / 2,
            l.y0 + y * l.scale + l.scale / 2,
        )
    });
    assert_eq!(img, render::shaded_relief(&dem));
    // Beside the relief: the colour bar's ramp colours and black label text.
    let panel: Vec<[u8; 3]> = (0..l.height)
        .flat_map(|y| (l.x0 + 121 * 6..l.width).map(move |x| (x, y)))
        .map(|(x, y)| fig.get_pixel(x, y).0)
        .collect();
    assert!(panel.contains(&render::ramp_rgb(1.0)) && panel.contains(&render::ramp_rgb(0.0)));
    assert!(panel.contains(&[0, 0, 0]));
    // Below it: the scale bar (black).
    let below = (l.y0 + 81 * 6..l.height)
        .flat_map(|y| (0..l.width).map(move |x| (x, y)))
        .filter(|&(x, y)| fig.get_pixel(x, y).0 == [0, 0, 0])
        .count();
    assert!(below > 100, "{below} black pixels under the relief");
    let first = *img.get_pixel(5, 5);
    assert!(img.pixels().any(|p| *p != first), "all pixels equal");
    for (r, c) in voids {
        assert_eq!(
            img.get_pixel(c as u32, r as u32).0,
            VOID_RGB,
            "void at ({r}, {c})"
        );
    }
    let magenta = img.pixels().filter(|p| p.0 == VOID_RGB).count();
    assert_eq!(magenta, voids.len(), "only voids are magenta");
    // The figure's void swatch shows voids' colour in the legend too.
    let swatch = fig.pixels().filter(|p| p.0 == VOID_RGB).count() as u32;
    assert!(
        swatch > voids.len() as u32 * l.scale * l.scale,
        "no void swatch"
    );
    // Brightness varies with the shade, not only with height: many distinct colours.
    let mut distinct: Vec<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    distinct.sort();
    distinct.dedup();
    assert!(distinct.len() > 500, "{} distinct colours", distinct.len());
    // No temporary files left behind.
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
}

#[test]
fn render_hillshade_lights_north_west_slopes() {
    // A ridge along north–south: the west flank faces the 315° sun, the east flank not.
    let (rows, cols) = (20, 41);
    let mut h = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            h[r * cols + c] = 1000.0 - 10.0 * (c as f32 - 20.0).abs();
        }
    }
    let dem = projected_dem(rows, cols, h, 0.0, 1900.0, 100.0, 100.0);
    let img = render::shaded_relief(&dem);
    let lum = |x: u32| {
        img.get_pixel(x, 10)
            .0
            .iter()
            .map(|&v| v as u32)
            .sum::<u32>()
    };
    // Same height on both sides (c = 10 and c = 30): same ramp colour, different shade.
    assert!(lum(10) > lum(30) + 30, "west {} east {}", lum(10), lum(30));
}

#[test]
fn render_downsamples_big_and_corrects_geographic_aspect() {
    let (rows, cols) = (300, 5000);
    let h: Vec<f32> = (0..rows * cols)
        .map(|i| ((i % cols) as f32 * 0.01).sin() * 100.0)
        .collect();
    let big = projected_dem(rows, cols, h, 0.0, 0.0, 10.0, 10.0);
    let (w, hgt) = image_size(&big);
    assert_eq!(w, 2048);
    assert_eq!(hgt, (300.0f64 * 2048.0 / 5000.0).round() as u32);
    let img = render::shaded_relief(&big);
    assert_eq!((img.width(), img.height()), (w, hgt));

    // 3″ posts at 60° N: about 46 m east × 93 m north, so about two pixel rows a post.
    let (rows, cols) = (101, 101);
    let h: Vec<f32> = (0..rows * cols).map(|i| (i % 97) as f32).collect();
    let s = 3.0 / 3600.0;
    let geo = Dem::new(rows, cols, h, Crs::Geographic, 10.0, 60.0 + 50.0 * s, s, s).unwrap();
    let (w, hgt) = image_size(&geo);
    let (dx, dy) = geo.spacing_m();
    assert_eq!(w, 101);
    assert_eq!(hgt, (101.0 * dy / dx).round() as u32);
    assert!((hgt as f64 / w as f64 - 2.0).abs() < 0.1, "{w}×{hgt}");
}

#[test]
fn render_svg_embeds_png_and_legend() {
    let dir = scratch("terrain_synth_render_svg");
    let dem = generate(Preset::Smooth, 5000.0, 5000.0, 90.0, 1).unwrap();
    let dem = with_voids(&dem, &[(3, 4)]);
    let path = dir.join("relief.svg");
    render::render(&dem, &path).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<?xml") || svg.starts_with("<svg"));
    assert!(svg.contains("<svg") && svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("version=\"1.1\""));
    // The PNG signature \x89PNG\r\n\x1a\n in base64.
    assert!(svg.contains("data:image/png;base64,iVBORw0KGgo"));
    assert!(svg.contains("synthetic smooth fBm seed 1"));
    assert!(svg.contains("linearGradient"));
    let s = dem.stats();
    assert!(
        svg.contains(&format!("{:.0} m", s.min_m)) && svg.contains(&format!("{:.0} m", s.max_m))
    );
    assert!(svg.contains(">void<"));
    // Balanced tags, roughly: every `<text` is closed.
    assert_eq!(svg.matches("<text").count(), svg.matches("</text>").count());
}

#[test]
fn render_rejects_unknown_extension() {
    let dir = scratch("terrain_synth_render_bad");
    let dem = generate(Preset::Smooth, 1000.0, 1000.0, 100.0, 1).unwrap();
    for name in ["relief.jpg", "relief", "relief.png.txt"] {
        let path = dir.join(name);
        assert!(is_invalid(render::render(&dem, &path)), "{name}");
        assert!(!path.exists());
    }
}

/// The measured table in `synth::Preset`'s documentation:
/// `cargo test --release -- --ignored preset_survey --nocapture`.
#[test]
#[ignore]
fn preset_survey() {
    for preset in [Preset::Smooth, Preset::Rough] {
        for size in [2000.0, 5000.0, 10_000.0, 20_000.0] {
            let mut line = format!("{preset:?} {size:>6} m:");
            for cell in [30.0, 60.0, 90.0, 100.0] {
                let st: Vec<_> = (1..=3)
                    .map(|seed| generate(preset, size, size, cell, seed).unwrap().stats())
                    .collect();
                let lo = st
                    .iter()
                    .map(|s| s.mean_slope_deg)
                    .fold(f64::INFINITY, f64::min);
                let hi = st.iter().map(|s| s.mean_slope_deg).fold(0.0, f64::max);
                line += &format!("  {cell} m: {lo:.2}–{hi:.2}° (std {:.2} m)", st[0].std_m);
            }
            println!("{line}");
        }
    }
    let _ = synth::MAX_POSTS;
}
