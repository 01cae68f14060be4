//! `render`: the simulated camera's frame time against the renderer it
//! replaced, in one run.
//!
//! The camera leg of `bench e2e` was 7 ms at the median, almost all of it
//! the sim-world's rasteriser (render.rs): a test of every shape at every
//! pixel and a `rand_distr` Gaussian per channel. This bench renders the
//! default scene (its obstacles walking, the arm drawn, the configured
//! noise) with today's [`Renderer::render_bytes`] (painter's order over
//! bounding boxes, inverse-CDF noise table) and, for the same world
//! snapshot, with the old algorithm kept as [`Renderer::render_per_pixel`]
//! (the baseline), alternately, so both see the same host. Single thread,
//! no real-time priority: the camera thread runs at normal priority too.
//!
//! Flags: `--frames N` (300), `--seed S` (1), `--noise-std G` (the scene's),
//! `--json`.

use apprentice_bench::{Figures, Out, SampleStats, goal};
use apprentice_daemon::rt::monotonic_ns;
use apprentice_sim_world::config::{Overrides, WorldConfig};
use apprentice_sim_world::render::Renderer;
use apprentice_sim_world::world::World;
use clap::Parser;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[derive(Parser, Debug)]
#[command(about = "The simulated camera's render time against the per-pixel renderer it replaced")]
struct Args {
    /// Frames rendered by each renderer.
    #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    frames: u32,
    /// Seed of the scene's person and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Pixel noise std, grey levels (default: the scene's).
    #[arg(long)]
    noise_std: Option<f64>,
    /// Print only the final JSON line.
    #[arg(long)]
    json: bool,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let out = Out {
        json_only: args.json,
    };
    let cfg = match WorldConfig::default_with(&Overrides {
        seed: Some(args.seed),
        noise_std: args.noise_std,
        ..Overrides::default()
    }) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("render: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let sigma = cfg.camera.noise_std;
    let mut world = World::new(&cfg);
    let mut renderer = Renderer::new(&cfg, args.seed);
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut fast = vec![0u8; renderer.frame_len()];
    let mut slow = vec![0u8; renderer.frame_len()];
    let (mut fast_ns, mut slow_ns) = (Vec::new(), Vec::new());
    // The world steps at 200 Hz, a frame every 6 steps (about 30 Hz); the
    // flange circles over the table so the arm blob moves too.
    for i in 0..u64::from(args.frames) {
        let a = i as f64 * 0.05;
        world.set_flange(
            Vector3::new(0.45 + 0.1 * a.cos(), 0.1 * a.sin(), 0.3),
            i * 33_000_000,
        );
        for _ in 0..6 {
            world.step(0.005);
        }
        let truth = world.truth(i, i);
        // Alternate which goes first, so neither always meets warm caches.
        let (t_fast, t_slow) = if i % 2 == 0 {
            let t0 = monotonic_ns();
            renderer.render_bytes(&truth, &mut fast);
            let t1 = monotonic_ns();
            renderer.render_per_pixel(&truth, sigma, &mut rng, &mut slow);
            (t1 - t0, monotonic_ns() - t1)
        } else {
            let t0 = monotonic_ns();
            renderer.render_per_pixel(&truth, sigma, &mut rng, &mut slow);
            let t1 = monotonic_ns();
            renderer.render_bytes(&truth, &mut fast);
            (monotonic_ns() - t1, t1 - t0)
        };
        fast_ns.push(t_fast);
        slow_ns.push(t_slow);
    }
    let (f, s) = (SampleStats::of(&fast_ns), SampleStats::of(&slow_ns));
    out.say(format!(
        "{} x {} px, {} obstacles, noise std {sigma}",
        cfg.camera.width_px,
        cfg.camera.height_px,
        cfg.obstacle.len()
    ));
    out.say(f.line("render (painter + table)"));
    out.say(s.line("baseline (per pixel)"));
    let ratio = s.p50_ns as f64 / f.p50_ns.max(1) as f64;
    out.say(format!("baseline / render at p50: {ratio:.2}"));
    let mut fig = Figures::new("render");
    fig.set("width_px", cfg.camera.width_px);
    fig.set("height_px", cfg.camera.height_px);
    fig.set("obstacles", cfg.obstacle.len());
    fig.set("noise_std", sigma);
    fig.set("seed", args.seed);
    fig.stats("render", &f);
    fig.stats("baseline_per_pixel", &s);
    fig.set(
        "ratio_baseline_to_render_p50",
        (ratio * 1000.0).round() / 1000.0,
    );
    // The e2e goal puts the camera's own leg at 1 ms at the median.
    fig.set("goal_render_p50_le_1ms", goal(f.p50_ns <= 1_000_000));
    fig.host();
    out.finish(&fig);
    std::process::ExitCode::SUCCESS
}
