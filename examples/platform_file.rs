//! Writes the paper's platform (`Platform::paper`) as a platform file:
//! `cargo run --example platform_file > testdata/platform/paper.json`.

fn main() {
    let p = freightsense::plan_wheels::Platform::paper();
    println!("{}", serde_json::to_string_pretty(&p).expect("a platform serialises"));
}
