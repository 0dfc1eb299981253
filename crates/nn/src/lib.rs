//! cmflow-nn: the CMFlow, CMFlow(T) and RaFlow networks (SPEC §2), their losses (§3), training
//! (§4) and inference, on burn 0.22 (flex CPU backend; `gpu` feature: wgpu).

pub mod batch;
pub mod bench;
pub mod error;
pub mod infer;
pub(crate) mod kernels;
pub mod loss;
pub(crate) mod metrics;
pub mod model;
pub(crate) mod neighbors;
pub mod saved_predictions;
pub mod scoring;
pub mod train;

pub use burn::prelude::Device;
pub use model::{ForwardOptions, ModelConfig, ModelKind, Network, Output, PairInput, SizePreset};

/// The CPU device (burn's flex backend) inference and CPU training run on.
pub fn cpu_device() -> Device {
    Device::flex()
}

/// The GPU device (burn's wgpu backend on the default adapter: Vulkan on Linux, Metal on macOS),
/// opened once per process so that an adapter that is missing is an error here rather than a
/// panic at the first tensor. Every later call returns the same device (one runtime, one shader
/// cache).
#[cfg(feature = "gpu")]
pub fn gpu_device() -> Result<Device, error::NnError> {
    static GPU: std::sync::OnceLock<Result<Device, String>> = std::sync::OnceLock::new();
    GPU.get_or_init(|| {
        let device = Device::wgpu_options().init().map_err(|e| e.to_string())?;
        tracing::info!(adapter = %device_name(&device), "wgpu device opened");
        Ok(device)
    })
    .clone()
    .map_err(|e| {
        error::NnError::Device(format!(
            "wgpu found no usable adapter ({e}); on Linux that needs a Vulkan driver \
             (`vulkaninfo --summary` lists them; Mesa's lavapipe, Debian package \
             `mesa-vulkan-drivers`, runs wgpu on the CPU)"
        ))
    })
}

/// Without the `gpu` feature there is no GPU device: a clear error instead.
#[cfg(not(feature = "gpu"))]
pub fn gpu_device() -> Result<Device, error::NnError> {
    Err(error::NnError::Device(
        "this binary was built without the `gpu` feature (rebuild with `cargo build --release --features gpu`)".into(),
    ))
}

/// The name a device reports: the adapter's for wgpu (`NVIDIA H100 PCIe`, `llvmpipe (LLVM 15.0.6,
/// 256 bits)`), `cpu (flex)` for the CPU backend.
pub fn device_name(device: &Device) -> String {
    #[cfg(feature = "gpu")]
    if let Some(identity) = device.identity() {
        return identity.name;
    }
    let _ = device;
    "cpu (flex)".into()
}

/// Makes glibc's allocator keep freed memory for reuse instead of returning every large block to
/// the kernel. The network's activations are hundreds of MB each, so by default every one is a
/// fresh `mmap` whose pages fault in on first touch (that was a third of the training step's CPU
/// time). Process-wide and idempotent; [`train::train`] and [`bench::run_bench`] call it, a CLI
/// may call it at start-up. A no-op on other platforms.
pub fn tune_allocator() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: mallopt only changes allocator parameters; it is called once, before the
        // large allocations it concerns.
        unsafe {
            // Serve large blocks from the heap (no mmap per block) and never trim it.
            libc::mallopt(libc::M_MMAP_MAX, 0);
            libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
            libc::mallopt(libc::M_TOP_PAD, 64 << 20);
        }
        tracing::debug!("allocator tuned for large reusable blocks");
    });
}
