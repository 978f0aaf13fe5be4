//! Prints the no-weights quality table (development helper; `mvtap quality` is the command).
use mvtap::geometry::refine::RefineParams;
use mvtap::klt::quality::{benchmark, markdown_table, Method, EVAL_SEEDS};
use mvtap::klt::KltParams;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(EVAL_SEEDS.len());
    let methods = [
        Method::PerView,
        Method::TriangulateFinal,
        Method::TriangulateWindow(8),
    ];
    let rows = benchmark(
        &EVAL_SEEDS[..n],
        &methods,
        &KltParams::default(),
        &RefineParams::default(),
    )
    .unwrap();
    print!("{}", markdown_table(&rows));
}
