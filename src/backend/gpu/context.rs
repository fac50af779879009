//! Getting a device (hello_compute's split): enumerating adapters, ranking them, and opening
//! a device with the adapter's own limits. Running on a device is `super::Gpu`'s job, so
//! tests can hand it whatever adapter they have (a software one in CI).

use std::fmt;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};

/// The back-ends we ask wgpu for (only the ones compiled in for the platform are used).
fn backends() -> wgpu::Backends {
    wgpu::Backends::VULKAN | wgpu::Backends::METAL | wgpu::Backends::DX12
}

fn instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: backends(),
        flags: wgpu::InstanceFlags::from_build_config().with_env(),
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    })
}

/// Preference order of adapter kinds: discrete > integrated > virtual > other > cpu.
fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// Every adapter wgpu finds, best first (discrete > integrated > virtual > other > cpu).
pub fn adapters() -> Vec<wgpu::Adapter> {
    let mut all = pollster::block_on(instance().enumerate_adapters(backends()));
    all.sort_by_key(|a| rank(a.get_info().device_type));
    all
}

/// The best adapter that is real hardware (not a CPU/software rasteriser), if any.
pub fn hardware_adapter() -> Option<wgpu::Adapter> {
    adapters()
        .into_iter()
        .find(|a| a.get_info().device_type != wgpu::DeviceType::Cpu)
}

/// What the `devices` command prints about one adapter.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct AdapterSummary {
    pub name: String,
    /// `Vulkan`, `Metal`, `Dx12`.
    pub backend: String,
    /// `DiscreteGpu`, `IntegratedGpu`, `VirtualGpu`, `Cpu`, `Other`.
    pub device_type: String,
    pub driver: String,
    pub driver_info: String,
    pub vendor: u32,
    pub device: u32,
    /// Whether `--backend auto` would pick it (real hardware).
    pub hardware: bool,
}

impl AdapterSummary {
    fn new(info: &wgpu::AdapterInfo) -> AdapterSummary {
        AdapterSummary {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: info.driver.clone(),
            driver_info: info.driver_info.clone(),
            vendor: info.vendor,
            device: info.device,
            hardware: info.device_type != wgpu::DeviceType::Cpu,
        }
    }
}

impl fmt::Display for AdapterSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({}, {}, driver {} {}, vendor {:#06x} device {:#06x})",
            self.name,
            self.backend,
            self.device_type,
            self.driver,
            self.driver_info,
            self.vendor,
            self.device
        )
    }
}

/// Every adapter, best first, for the `devices` command.
pub fn list_adapters() -> Vec<AdapterSummary> {
    adapters()
        .iter()
        .map(|a| AdapterSummary::new(&a.get_info()))
        .collect()
}

/// An open device and its queue. Cheap to clone (wgpu handles are reference counted), so one
/// device can serve many problems.
#[derive(Clone)]
pub struct GpuDevice {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) info: wgpu::AdapterInfo,
    pub(crate) limits: wgpu::Limits,
    /// Errors no error scope caught (device loss, internal errors): recorded here instead of
    /// wgpu's default handler, which panics; the next `evaluate` reports them.
    pub(crate) uncaptured: Arc<Mutex<Option<String>>>,
}

impl fmt::Debug for GpuDevice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GpuDevice")
            .field("adapter", &self.info.name)
            .field("backend", &self.info.backend)
            .finish()
    }
}

impl GpuDevice {
    /// Opens a device on `adapter` with the adapter's full limits (large storage bindings
    /// mean fewer motion segments and batches).
    pub fn new(adapter: &wgpu::Adapter) -> Result<GpuDevice> {
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("mocap-retarget"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| Error::Gpu(format!("{}: cannot open a device: {e}", info.name)))?;
        let uncaptured = Arc::new(Mutex::new(None));
        let sink = Arc::clone(&uncaptured);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut slot = sink.lock().unwrap_or_else(|p| p.into_inner());
            slot.get_or_insert_with(|| e.to_string());
        }));
        Ok(GpuDevice {
            device,
            queue,
            info,
            limits,
            uncaptured,
        })
    }

    /// The best adapter of any kind, a software one included (tests, `--backend gpu`).
    pub fn best() -> Result<GpuDevice> {
        let adapter = adapters().into_iter().next().ok_or_else(|| {
            Error::Gpu(
                "no wgpu adapter found (install a Vulkan driver, or Mesa's lavapipe for a \
                 software one)"
                    .into(),
            )
        })?;
        GpuDevice::new(&adapter)
    }

    /// The adapter this device was opened on.
    pub fn info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// The device's limits (those of its adapter).
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    /// Takes an error recorded by the uncaptured-error handler, if any.
    pub(crate) fn take_uncaptured(&self) -> Option<String> {
        self.uncaptured
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
    }
}
