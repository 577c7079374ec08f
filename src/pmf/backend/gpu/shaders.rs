//! The WGSL sources (`shaders/*.wgsl`), one entry point (`main`) per file, each with
//! `shaders/common.wgsl` prepended, and the binding layout each one declares.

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

/// The compute shaders, one per file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Shader {
    Loglik,
    ReduceMax,
    Weight,
    Sum,
    ReduceSum,
    Normalize,
    Moments,
    ReduceMoments,
    ConvX,
    ConvY,
    Conv2d,
    Regrid,
}

macro_rules! with_common {
    ($file:literal) => {
        concat!(
            include_str!("../../../../shaders/common.wgsl"),
            "\n",
            include_str!(concat!("../../../../shaders/", $file))
        )
    };
}

/// `shaders/common.wgsl` alone (for tests).
pub const COMMON: &str = include_str!("../../../../shaders/common.wgsl");

impl Shader {
    /// Every shader, in a fixed order (the pipeline table's index order).
    pub const ALL: [Shader; 12] = [
        Shader::Loglik,
        Shader::ReduceMax,
        Shader::Weight,
        Shader::Sum,
        Shader::ReduceSum,
        Shader::Normalize,
        Shader::Moments,
        Shader::ReduceMoments,
        Shader::ConvX,
        Shader::ConvY,
        Shader::Conv2d,
        Shader::Regrid,
    ];

    /// Position in [`Shader::ALL`].
    pub fn index(self) -> usize {
        Shader::ALL
            .iter()
            .position(|s| *s == self)
            .expect("every shader is in ALL")
    }

    /// The file stem, e.g. `loglik` for `shaders/loglik.wgsl`.
    pub fn name(self) -> &'static str {
        match self {
            Shader::Loglik => "loglik",
            Shader::ReduceMax => "reduce_max",
            Shader::Weight => "weight",
            Shader::Sum => "sum",
            Shader::ReduceSum => "reduce_sum",
            Shader::Normalize => "normalize",
            Shader::Moments => "moments",
            Shader::ReduceMoments => "reduce_moments",
            Shader::ConvX => "conv_x",
            Shader::ConvY => "conv_y",
            Shader::Conv2d => "conv2d",
            Shader::Regrid => "regrid",
        }
    }

    /// The pipeline label, `vtrn.<shader>`.
    pub fn label(self) -> String {
        format!("vtrn.{}", self.name())
    }

    /// The full source: `common.wgsl` followed by the shader's file.
    pub fn source(self) -> &'static str {
        match self {
            Shader::Loglik => with_common!("loglik.wgsl"),
            Shader::ReduceMax => with_common!("reduce_max.wgsl"),
            Shader::Weight => with_common!("weight.wgsl"),
            Shader::Sum => with_common!("sum.wgsl"),
            Shader::ReduceSum => with_common!("reduce_sum.wgsl"),
            Shader::Normalize => with_common!("normalize.wgsl"),
            Shader::Moments => with_common!("moments.wgsl"),
            Shader::ReduceMoments => with_common!("reduce_moments.wgsl"),
            Shader::ConvX => with_common!("conv_x.wgsl"),
            Shader::ConvY => with_common!("conv_y.wgsl"),
            Shader::Conv2d => with_common!("conv2d.wgsl"),
            Shader::Regrid => with_common!("regrid.wgsl"),
        }
    }

    /// The bindings of group 0, in binding order (binding 0 is always the uniform).
    pub fn bindings(self) -> &'static [BindingKind] {
        use BindingKind::*;
        match self {
            Shader::Loglik => &[Uniform, Read, Read, ReadWrite, ReadWrite],
            Shader::Weight => &[Uniform, Read, ReadWrite, Read, ReadWrite],
            Shader::Normalize => &[Uniform, ReadWrite, Read],
            Shader::ConvX | Shader::ConvY | Shader::Conv2d => &[Uniform, Read, ReadWrite, Read],
            Shader::ReduceMax
            | Shader::Sum
            | Shader::ReduceSum
            | Shader::Moments
            | Shader::ReduceMoments
            | Shader::Regrid => &[Uniform, Read, ReadWrite],
        }
    }
}
