//! The compute shaders as one table: a [`Shader`] indexes its row of [`SHADERS`], a
//! [`ShaderSpec`] with everything the host needs to build the shader's pipeline and to
//! run its CPU port.
//!
//! Adding a shader: write `shaders/<name>.wgsl` (one entry point `main` of `WG`
//! invocations and its uniform struct; `shaders/common.wgsl` is prepended), the
//! struct's Rust copy in [`super::params`], its line-by-line port in [`super::port`],
//! one row in the `shader_table!` below and one [`Op`](super::engine::Op) constructor
//! that names its buffers. The naga test checks the row against the WGSL.

use super::params::*;
use super::port::{self, PortFn};

/// What a binding of group 0 is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BindingKind {
    /// `var<uniform>`.
    Uniform,
    /// `var<storage, read>`.
    Read,
    /// `var<storage, read_write>`.
    ReadWrite,
}

/// One compute shader (a row of [`SHADERS`]).
#[derive(Debug, Clone, Copy)]
pub struct ShaderSpec {
    /// The file stem, e.g. `loglik` for `shaders/loglik.wgsl`.
    pub name: &'static str,
    /// The full source: `common.wgsl` followed by the shader's file.
    pub source: &'static str,
    /// The entry point (every file has exactly one).
    pub entry_point: &'static str,
    /// Invocations per workgroup (x) the entry point declares.
    pub workgroup_size: u32,
    /// The bindings of group 0, in binding order (binding 0 is always the uniform).
    pub bindings: &'static [BindingKind],
    /// Bytes of the uniform: the size of its Rust copy in [`super::params`].
    pub uniform_bytes: usize,
    /// Runs the shader's CPU port on a [`port::PortEngine`].
    pub port: PortFn,
}

/// The most bytes of any shader's uniform (checked at compile time for every row).
pub const MAX_UNIFORM_BYTES: usize = 96;

/// Defines [`Shader`], [`Shader::ALL`] and [`SHADERS`] from one row per shader:
/// `Variant("file stem", [bindings], UniformType, port function)`.
macro_rules! shader_table {
    ($($variant:ident($name:literal, [$($binding:ident),*], $uniform:ty, $port:path)),* $(,)?) => {
        /// The compute shaders, one per file; each indexes its row of [`SHADERS`].
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum Shader {
            $(
                #[doc = concat!("`shaders/", $name, ".wgsl`.")]
                $variant,
            )*
        }

        impl Shader {
            /// Every shader, in table order.
            pub const ALL: [Shader; [$($name),*].len()] = [$(Shader::$variant),*];
        }

        /// The shader table, in [`Shader`] order.
        pub static SHADERS: [ShaderSpec; Shader::ALL.len()] = [$(ShaderSpec {
            name: $name,
            source: concat!(
                include_str!("../../../../shaders/common.wgsl"),
                "\n",
                include_str!(concat!("../../../../shaders/", $name, ".wgsl"))
            ),
            entry_point: "main",
            workgroup_size: WG,
            bindings: &[$(BindingKind::$binding),*],
            uniform_bytes: std::mem::size_of::<$uniform>(),
            port: $port,
        }),*];

        const _: () = {
            $(assert!(std::mem::size_of::<$uniform>() <= MAX_UNIFORM_BYTES);)*
        };
    };
}

shader_table! {
    Loglik("loglik", [Uniform, Read, Read, ReadWrite, ReadWrite], LoglikParams, port::run_loglik),
    ReduceMax("reduce_max", [Uniform, Read, ReadWrite], ReduceParams, port::run_reduce_max),
    Weight("weight", [Uniform, Read, Read, Read, ReadWrite], WeightParams, port::run_weight),
    ReduceSum2("reduce_sum2", [Uniform, Read, ReadWrite], ReduceParams, port::run_reduce_sum2),
    Posterior("posterior", [Uniform, Read, ReadWrite, Read], PosteriorParams, port::run_posterior),
    Sum("sum", [Uniform, Read, ReadWrite], SumParams, port::run_sum),
    ReduceSum("reduce_sum", [Uniform, Read, ReadWrite], ReduceParams, port::run_reduce_sum),
    Normalize("normalize", [Uniform, ReadWrite, Read], NormParams, port::run_normalize),
    Moments("moments", [Uniform, Read, ReadWrite], MomentParams, port::run_moments),
    ReduceMoments("reduce_moments", [Uniform, Read, ReadWrite], ReduceParams, port::run_reduce_moments),
    ConvX("conv_x", [Uniform, Read, ReadWrite, Read], ConvParams, port::run_conv_x),
    ConvY("conv_y", [Uniform, Read, ReadWrite, Read], ConvParams, port::run_conv_y),
    Conv2d("conv2d", [Uniform, Read, ReadWrite, Read], ConvParams, port::run_conv2d),
    Regrid("regrid", [Uniform, Read, ReadWrite], RegridParams, port::run_regrid),
    MassOutside("mass_outside", [Uniform, Read, ReadWrite], MassOutsideParams, port::run_mass_outside),
}

/// `shaders/common.wgsl` alone (for tests).
pub const COMMON: &str = include_str!("../../../../shaders/common.wgsl");

impl Shader {
    /// The shader's row of [`SHADERS`].
    pub fn spec(self) -> &'static ShaderSpec {
        &SHADERS[self.index()]
    }

    /// Position in [`Shader::ALL`] and [`SHADERS`] (the pipeline table's index).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The file stem, e.g. `loglik` for `shaders/loglik.wgsl`.
    pub fn name(self) -> &'static str {
        self.spec().name
    }

    /// The pipeline label, `vtrn.<shader>`.
    pub fn label(self) -> String {
        format!("vtrn.{}", self.name())
    }

    /// The full source: `common.wgsl` followed by the shader's file.
    pub fn source(self) -> &'static str {
        self.spec().source
    }

    /// The bindings of group 0, in binding order (binding 0 is always the uniform).
    pub fn bindings(self) -> &'static [BindingKind] {
        self.spec().bindings
    }
}
