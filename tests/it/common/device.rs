//! The one GPU device a test process shares, and the skip/require policy when there is
//! no adapter.

/// The shared GPU device of this test process, as a backend factory.
pub struct Gpu(pub std::sync::Arc<vtrn::pmf::backend::gpu::GpuContext>);

impl Gpu {
    /// A fresh GPU backend (own buffers) on the shared device.
    pub fn backend(&self) -> vtrn::pmf::backend::gpu::GpuBackend {
        vtrn::pmf::backend::gpu::GpuBackend::new(self.0.clone()).expect("GPU backend")
    }
}

/// The shared GPU backend factory (one device per test process, created on first use
/// and shared by every test), or `None` with a printed `SKIP:` reason when no adapter
/// exists. Panics (fails the test) when no adapter exists and `VTRN_REQUIRE_GPU=1`.
/// An adapter that exists but fails to create a device always fails the test.
pub fn gpu() -> Option<Gpu> {
    use vtrn::pmf::backend::gpu;
    if gpu::adapters().is_empty() {
        if std::env::var("VTRN_REQUIRE_GPU").as_deref() == Ok("1") {
            panic!(
                "VTRN_REQUIRE_GPU=1 but no GPU adapter exists (for lavapipe: WGPU_BACKEND=vulkan VK_DRIVER_FILES=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json)"
            );
        }
        eprintln!("SKIP: no GPU adapter (set VTRN_REQUIRE_GPU=1 to make this a failure)");
        return None;
    }
    Some(Gpu(
        gpu::GpuContext::shared(None).expect("an adapter exists, so its device must work")
    ))
}
