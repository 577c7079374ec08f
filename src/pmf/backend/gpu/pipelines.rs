//! The compute pipelines of every shader on one device: a bind-group layout and a
//! pipeline per row of the shader table, labelled `vtrn.<shader>`, each built inside a
//! validation error scope so that an invalid shader is a typed [`GpuError`].

use super::error::GpuError;
use super::shaders::{BindingKind, Buffer, Shader};
use crate::error::Result;
use std::borrow::Cow;

/// Every shader's bind-group layout and pipeline, in [`Shader::ALL`] order, built on
/// `device` of the adapter `adapter` (named in the errors).
pub(super) fn build_all(
    device: &wgpu::Device,
    adapter: &str,
) -> Result<(Vec<wgpu::BindGroupLayout>, Vec<wgpu::ComputePipeline>)> {
    let mut layouts = Vec::new();
    let mut pipelines = Vec::new();
    for sh in Shader::ALL {
        let (bgl, pipeline) = build(device, sh, adapter)?;
        layouts.push(bgl);
        pipelines.push(pipeline);
    }
    Ok((layouts, pipelines))
}

/// The bind-group layout and the pipeline of `sh`, inside a validation error scope.
fn build(
    device: &wgpu::Device,
    sh: Shader,
    adapter: &str,
) -> Result<(wgpu::BindGroupLayout, wgpu::ComputePipeline)> {
    let label = sh.label();
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let entries = layout_entries(sh);
    let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(&label),
        entries: &entries,
    });
    let desc = wgpu::ShaderModuleDescriptor {
        label: Some(&label),
        source: wgpu::ShaderSource::Wgsl(Cow::Borrowed(sh.source())),
    };
    // Without runtime bounds checks (loop bounding stays on): every index the
    // shaders form is in range for the ops the engines accept, as
    // `engine::check_in_range` states shader by shader and checks before each
    // dispatch (both engines, so the port tests exercise it too).
    let checks = wgpu::ShaderRuntimeChecks {
        bounds_checks: false,
        ..wgpu::ShaderRuntimeChecks::checked()
    };
    // SAFETY: wgpu requires that the shaders never index out of bounds with
    // the checks off; `Arena::run` refuses any op `check_in_range` cannot
    // prove in range, before recording it.
    let module = unsafe { device.create_shader_module_trusted(desc, checks) };
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(&label),
        bind_group_layouts: &[Some(&bgl)],
        immediate_size: 0,
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(&label),
        layout: Some(&layout),
        module: &module,
        entry_point: Some(sh.spec().entry_point),
        compilation_options: Default::default(),
        cache: None,
    });
    if let Some(e) = pollster::block_on(scope.pop()) {
        return Err(GpuError::ShaderValidation {
            adapter: adapter.to_string(),
            pipeline: label,
            message: e.to_string(),
        }
        .into());
    }
    Ok((bgl, pipeline))
}

/// The layout entries of `sh`'s bindings of group 0, in binding order.
fn layout_entries(sh: Shader) -> Vec<wgpu::BindGroupLayoutEntry> {
    sh.bindings()
        .iter()
        .enumerate()
        .map(|(b, (buf, kind))| wgpu::BindGroupLayoutEntry {
            binding: b as u32,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: match kind {
                    BindingKind::Uniform => wgpu::BufferBindingType::Uniform,
                    BindingKind::Read => wgpu::BufferBindingType::Storage { read_only: true },
                    BindingKind::ReadWrite => wgpu::BufferBindingType::Storage { read_only: false },
                },
                // The item table (binding 0) is one window of the engine's
                // item buffer, chosen per dispatch by a dynamic offset, so
                // that one bind group serves every dispatch of a shader.
                has_dynamic_offset: *buf == Buffer::Items,
                min_binding_size: None,
            },
            count: None,
        })
        .collect()
}
