//! The compute shaders as one table: a [`Shader`] indexes its row of [`SHADERS`], a
//! [`ShaderSpec`] with everything the host needs to build the shader's pipeline and to
//! bind its buffers.
//!
//! Adding a shader: write `shaders/<name>.wgsl` (one entry point `main` of `WG`
//! invocations, its params struct and its `Item` table at binding 0;
//! `shaders/common.wgsl` is prepended), the
//! struct's Rust copy in [`super::params`], its line-by-line CPU twin in [`super::port`]
//! (and its arm in `port::port_of`, which the compiler asks for), one row in the
//! `shader_table!` below and one [`Op`](super::engine::Op) constructor that names its
//! buffers. The naga test checks the row against the WGSL.
//!
//! This file imports only [`super::params`]: the engine's ops, the CPU twins and the
//! pipelines all read the table, so it sits below them.

use super::params::*;

/// How a binding of group 0 is accessed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BindingKind {
    /// `var<uniform>` (the item table).
    Uniform,
    /// `var<storage, read>`.
    Read,
    /// `var<storage, read_write>`.
    ReadWrite,
}

/// The engine buffer a binding of group 0 is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Buffer {
    /// The dispatch's item table (binding 0 of every shader): a uniform array of
    /// [`MAX_ITEMS`] `Item { p: <params>, b: Bases }`, one
    /// per filter of the dispatch, bound with a dynamic offset.
    Items,
    /// The DEM posts.
    Dem,
    /// Every filter's density regions (f32).
    Cells,
    /// First-pass reduction partials.
    Partials,
    /// The f32 scalars.
    Scalars,
    /// The reduced moments, one per filter.
    Moments,
    /// Convolution taps.
    Taps,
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
    /// The bindings of group 0, in binding order (binding 0 is always the item table).
    pub bindings: &'static [(Buffer, BindingKind)],
    /// Bytes of the shader's params: the size of its Rust copy in [`super::params`]
    /// (an item is these followed by a [`Bases`]).
    pub params_bytes: usize,
    /// Bytes of one first-pass partial the shader writes or reads (4: f32, 8: vec2,
    /// 36: [`MomentPartial`]); 0 when it binds no partials.
    pub partial_bytes: usize,
}

/// The most bytes of any shader's params (checked at compile time for every row).
pub const MAX_PARAMS_BYTES: usize = 96;
/// The most bytes of one item (params and [`Bases`]).
pub const MAX_ITEM_BYTES: usize = MAX_PARAMS_BYTES + BASES_BYTES;

/// Defines [`Shader`], [`Shader::ALL`] and [`SHADERS`] from one row per shader:
/// `Variant("file stem", [buffer: access, …], ParamsType, partial bytes)`.
macro_rules! shader_table {
    ($($variant:ident($name:literal, [$($buf:ident: $binding:ident),*], $params:ty, $partial:expr)),* $(,)?) => {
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
            bindings: &[$((Buffer::$buf, BindingKind::$binding)),*],
            params_bytes: std::mem::size_of::<$params>(),
            partial_bytes: $partial,
        }),*];

        const _: () = {
            $(assert!(std::mem::size_of::<$params>() <= MAX_PARAMS_BYTES);)*
        };
    };
}

shader_table! {
    Loglik("loglik", [Items: Uniform, Dem: Read, Cells: ReadWrite, Partials: ReadWrite], LoglikParams, 8),
    ReduceMax("reduce_max", [Items: Uniform, Partials: Read, Scalars: ReadWrite], ReduceParams, 8),
    Weight("weight", [Items: Uniform, Cells: Read, Scalars: Read, Partials: ReadWrite], WeightParams, 8),
    ReduceSum2("reduce_sum2", [Items: Uniform, Partials: Read, Scalars: ReadWrite], ReduceParams, 8),
    Posterior("posterior", [Items: Uniform, Cells: ReadWrite, Scalars: Read], PosteriorParams, 0),
    Sum("sum", [Items: Uniform, Cells: Read, Partials: ReadWrite], SumParams, 4),
    ReduceSum("reduce_sum", [Items: Uniform, Partials: Read, Scalars: ReadWrite], ReduceParams, 4),
    Normalize("normalize", [Items: Uniform, Cells: ReadWrite, Scalars: Read], NormParams, 0),
    Moments("moments", [Items: Uniform, Cells: Read, Partials: ReadWrite], MomentParams, 36),
    ReduceMoments("reduce_moments", [Items: Uniform, Partials: Read, Moments: ReadWrite], ReduceParams, 36),
    ConvX("conv_x", [Items: Uniform, Cells: ReadWrite, Taps: Read], ConvParams, 0),
    ConvY("conv_y", [Items: Uniform, Cells: ReadWrite, Taps: Read], ConvParams, 0),
    Conv2d("conv2d", [Items: Uniform, Cells: ReadWrite, Taps: Read], ConvParams, 0),
    Regrid("regrid", [Items: Uniform, Cells: ReadWrite], RegridParams, 0),
    MassOutside("mass_outside", [Items: Uniform, Cells: Read, Partials: ReadWrite], MassOutsideParams, 8),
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

    /// The bindings of group 0, in binding order (binding 0 is always the item table).
    pub fn bindings(self) -> &'static [(Buffer, BindingKind)] {
        self.spec().bindings
    }
}
