//! Times rten and tract-onnx on one ONNX model with the fixed test input
//! (`((7c + 3y + 5x) mod 17) / 16`), median of N runs after one warm-up, at
//! the given thread count, and compares each output with onnxruntime's
//! (a float32 file). Prints one JSON line per runtime.
//!
//! `onnx-runtimes MODEL.onnx H W THREADS RUNS [REFERENCE.bin]`

use rten_tensor::{AsView, NdTensor, Tensor};
use std::time::Instant;
use tract_onnx::prelude::*;

fn fixed_input(h: usize, w: usize) -> Vec<f32> {
    let mut v = Vec::with_capacity(3 * h * w);
    for c in 0..3 {
        for y in 0..h {
            for x in 0..w {
                v.push(((7 * c + 3 * y + 5 * x) % 17) as f32 / 16.0);
            }
        }
    }
    v
}

fn median(mut t: Vec<f64>) -> f64 {
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn max_diff(a: &[f32], b: Option<&[f32]>) -> Option<f64> {
    let b = b?;
    (a.len() == b.len()).then(|| a.iter().zip(b).map(|(x, y)| (x - y).abs() as f64).fold(0.0, f64::max))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let (path, h, w, threads, runs) = (&a[0], a[1].parse()?, a[2].parse()?, a[3].parse::<usize>()?, a[4].parse()?);
    let reference: Option<Vec<f32>> = a.get(5).map(|p| {
        std::fs::read(p).unwrap().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    });
    let input = fixed_input(h, w);

    // rten
    let t0 = Instant::now();
    let model = rten::Model::load_file(path)?;
    let load_rten = t0.elapsed().as_secs_f64();
    let pool = std::sync::Arc::new(rten::ThreadPool::with_num_threads(threads));
    let run_rten = || -> Vec<f32> {
        let x = NdTensor::from_data([1, 3, h, w], input.clone());
        let opts = rten::RunOptions::default().with_thread_pool(Some(pool.clone()));
        let y: Tensor<f32> = model.run_one(x.view().into(), Some(opts)).unwrap().try_into().unwrap();
        y.to_vec()
    };
    let out = run_rten();
    let times: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(run_rten());
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    println!(
        "{}",
        serde_json::json!({"runtime": "rten", "threads": threads, "median_ms": median(times), "load_s": load_rten,
            "max_abs_diff_vs_onnxruntime": max_diff(&out, reference.as_deref())})
    );

    // tract
    tract_onnx::prelude::multithread::set_default_executor(if threads > 1 {
        tract_onnx::prelude::multithread::Executor::multithread(threads)
    } else {
        tract_onnx::prelude::multithread::Executor::SingleThread
    });
    let t0 = Instant::now();
    let plan = tract_onnx::onnx()
        .model_for_path(path)?
        .with_input_fact(0, f32::fact([1, 3, h, w]).into())?
        .into_optimized()?
        .into_runnable()?;
    let load_tract = t0.elapsed().as_secs_f64();
    let run_tract = || -> Vec<f32> {
        let x: Tensor4 = tract_ndarray::Array4::from_shape_vec((1, 3, h, w), input.clone()).unwrap().into();
        let y = plan.run(tvec!(x.into())).unwrap();
        y[0].to_plain_array_view::<f32>().unwrap().iter().copied().collect()
    };
    let out = run_tract();
    let times: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(run_tract());
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    println!(
        "{}",
        serde_json::json!({"runtime": "tract", "threads": threads, "median_ms": median(times), "load_s": load_tract,
            "max_abs_diff_vs_onnxruntime": max_diff(&out, reference.as_deref())})
    );
    Ok(())
}

type Tensor4 = tract_onnx::prelude::Tensor;
