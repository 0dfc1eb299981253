//! The thread count changes no result: one epoch trained on one worker thread and on three
//! reaches the same weights bit for bit. The fused kernels sum fixed blocks of rows in block
//! order, and the thread that prepares the next step only builds inputs from the data.

use cmflow_nn::loss::Supervision;
use cmflow_nn::model::SizePreset;
use cmflow_nn::train::{TrainConfig, train};

mod common;
use common::{make_store, weights};

#[test]
fn one_thread_and_three_train_the_same_weights() {
    let dir = tempfile::tempdir().unwrap();
    let store = make_store(dir.path());
    // Enough points that the encoders' pair rows span many blocks of the kernels.
    let cfg = TrainConfig {
        size: SizePreset::Small,
        supervision: "o".parse::<Supervision>().unwrap(),
        epochs: 1,
        batch_size: 4,
        val_batch_size: 4,
        points: 128,
        ..TrainConfig::default()
    };
    let run = |threads: usize| {
        let out = dir.path().join(format!("threads-{threads}"));
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| train(&cfg, &store, &out, &|_| {})).unwrap();
        weights(&cfg, &out.join("last.safetensors"))
    };
    let (one, three) = (run(1), run(3));
    assert!(!one.is_empty());
    assert!(one == three, "weights differ between 1 and 3 threads");
}
