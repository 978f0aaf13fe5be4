//! Generation speed of `mvtap synth`: frames per second at 256x256, 4 views.
//! Run with `cargo bench --bench synth`.

fn main() {
    let params = mvtap::synth::SynthParams {
        seed: 1,
        views: 4,
        frames: 24,
        height: 256,
        width: 256,
        points: 256,
        ..Default::default()
    };
    // Warm-up (thread pool, page faults).
    let _ = mvtap::synth::generate(&mvtap::synth::SynthParams {
        frames: 2,
        ..params.clone()
    });
    let runs = 3;
    let start = std::time::Instant::now();
    for _ in 0..runs {
        let scene = mvtap::synth::generate(&params).expect("valid parameters");
        std::hint::black_box(&scene.video);
    }
    let secs = start.elapsed().as_secs_f64() / runs as f64;
    let images = (params.views * params.frames) as f64;
    println!(
        "synth 256x256, {} views x {} frames, {} points, {}x{} supersampling: {:.3} s/scene, \
         {:.1} time steps/s ({:.1} view images/s), {} threads",
        params.views,
        params.frames,
        params.points,
        params.supersample,
        params.supersample,
        secs,
        params.frames as f64 / secs,
        images / secs,
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    );
}
