//! Which instruction set the owned kernels run on: the best one this CPU has, or the one
//! `ZM_ISA` names (for tests and benchmarks), and a switch for tests that run every one.
//!
//! Every ISA reads the same packed panels ([`crate::PackedRhs`]); only the register tile
//! differs. [`Isa::Scalar`] is the reference: the callers' own fallbacks (the `gemm` crate,
//! burn's standard ops) instead of the packed kernels.

use std::fmt;
use std::sync::atomic::{AtomicU8, Ordering};

/// An instruction set the owned kernels have a path for, best first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Isa {
    /// x86-64 with AVX-512F: a 6×64 tile in 24 zmm accumulators.
    Avx512,
    /// x86-64 with AVX2 and FMA: 6×16 tiles in 12 ymm accumulators, four per panel.
    Avx2,
    /// aarch64 Advanced SIMD: 6×16 tiles in 24 q-register accumulators, four per panel.
    Neon,
    /// No owned SIMD kernel: the callers' reference paths.
    Scalar,
}

/// The environment variable that forces an ISA.
pub const ISA_ENV: &str = "ZM_ISA";

/// A named ISA that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IsaError {
    /// Not one of `avx512`, `avx2`, `neon`, `scalar`.
    Unknown(String),
    /// This CPU lacks it.
    Unsupported { asked: Isa, available: Vec<Isa> },
}

impl fmt::Display for IsaError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names = |isas: &[Isa]| isas.iter().map(|i| i.name()).collect::<Vec<_>>().join(", ");
        match self {
            IsaError::Unknown(name) => write!(
                f,
                "{ISA_ENV}={name:?} is not an ISA; expected one of {}",
                names(&Isa::ALL)
            ),
            IsaError::Unsupported { asked, available } => write!(
                f,
                "{ISA_ENV}={} asks for an instruction set this CPU lacks; it has {}",
                asked.name(),
                names(available)
            ),
        }
    }
}

impl std::error::Error for IsaError {}

impl Isa {
    /// Every ISA, best first.
    pub const ALL: [Isa; 4] = [Isa::Avx512, Isa::Avx2, Isa::Neon, Isa::Scalar];

    /// The name `ZM_ISA` takes and reports print.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Neon => "neon",
            Isa::Scalar => "scalar",
        }
    }

    /// The ISA called `name` (case-insensitive).
    pub fn parse(name: &str) -> Result<Isa, IsaError> {
        Isa::ALL
            .into_iter()
            .find(|isa| isa.name().eq_ignore_ascii_case(name.trim()))
            .ok_or_else(|| IsaError::Unknown(name.to_string()))
    }

    /// Whether this CPU runs it.
    pub fn supported(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "aarch64")]
            Isa::Neon => std::arch::is_aarch64_feature_detected!("neon"),
            Isa::Scalar => true,
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }

    /// Every ISA this CPU runs, best first (always ends with [`Isa::Scalar`]).
    pub fn available() -> Vec<Isa> {
        Isa::ALL.into_iter().filter(|isa| isa.supported()).collect()
    }

    /// The best ISA this CPU runs.
    pub fn best() -> Isa {
        Isa::available()[0]
    }

    /// `ZM_ISA`'s ISA when it is set (an error when it is unknown or this CPU lacks it), else
    /// [`Isa::best`].
    pub fn from_env() -> Result<Isa, IsaError> {
        match std::env::var(ISA_ENV) {
            Ok(name) if !name.trim().is_empty() => Isa::parse(&name)?.require(),
            _ => Ok(Isa::best()),
        }
    }

    /// `self` when this CPU runs it, else the error that says what it has.
    pub fn require(self) -> Result<Isa, IsaError> {
        if self.supported() {
            Ok(self)
        } else {
            Err(IsaError::Unsupported {
                asked: self,
                available: Isa::available(),
            })
        }
    }

    fn code(self) -> u8 {
        Isa::ALL
            .iter()
            .position(|&isa| isa == self)
            .expect("listed") as u8
            + 1
    }
}

impl fmt::Display for Isa {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The ISA in use: 0 until first asked for, then [`Isa::code`].
static ACTIVE: AtomicU8 = AtomicU8::new(0);

/// The ISA the kernels run on now: [`Isa::from_env`] on first use, or what [`set_isa`] chose.
///
/// Panics when `ZM_ISA` names an ISA that is unknown or missing from this CPU: a forced ISA
/// never falls back silently. Programs call [`init_isa`] first to report that as an error.
pub fn active_isa() -> Isa {
    match ACTIVE.load(Ordering::Relaxed) {
        0 => match init_isa() {
            Ok(isa) => isa,
            Err(e) => panic!("{e}"),
        },
        code => Isa::ALL[usize::from(code) - 1],
    }
}

/// Read `ZM_ISA` (see [`Isa::from_env`]) and make its ISA the active one.
pub fn init_isa() -> Result<Isa, IsaError> {
    let isa = Isa::from_env()?;
    ACTIVE.store(isa.code(), Ordering::Relaxed);
    Ok(isa)
}

/// Make `isa` the active ISA for the whole process, from the next product on (tests that run
/// each ISA in turn hold a lock around their loop). An error when this CPU lacks it.
pub fn set_isa(isa: Isa) -> Result<(), IsaError> {
    ACTIVE.store(isa.require()?.code(), Ordering::Relaxed);
    Ok(())
}

/// Whether the packed kernels run now: any ISA but [`Isa::Scalar`]. Without them the callers
/// keep their reference paths.
pub fn packed_available() -> bool {
    active_isa() != Isa::Scalar
}

/// Run `body` once under each ISA this CPU has, best first, [`Isa::Scalar`] last, then put
/// back the ISA that was active. For tests: every kernel test covers every path the machine
/// can run. Calls are serialized by one lock, so two such loops in one test binary never
/// switch the ISA under each other.
pub fn on_each_isa(mut body: impl FnMut(Isa)) {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    // A failed test's panic poisons the lock; the next test may still take it.
    let _held = LOCK
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    struct Restore(Isa);
    impl Drop for Restore {
        fn drop(&mut self) {
            ACTIVE.store(self.0.code(), Ordering::Relaxed);
        }
    }
    let _restore = Restore(active_isa());
    for isa in Isa::available() {
        ACTIVE.store(isa.code(), Ordering::Relaxed);
        body(isa);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_unknown_names_list_the_choices() {
        for isa in Isa::ALL {
            assert_eq!(Isa::parse(isa.name()), Ok(isa));
        }
        assert_eq!(Isa::parse(" AVX2 "), Ok(Isa::Avx2));
        let err = Isa::parse("sse9").unwrap_err().to_string();
        assert!(err.contains("avx512, avx2, neon, scalar"), "{err}");
    }

    #[test]
    fn an_isa_this_cpu_lacks_is_refused_with_what_it_has() {
        let missing = Isa::ALL.into_iter().find(|isa| !isa.supported());
        // x86-64 lacks NEON and aarch64 lacks AVX: one is always missing.
        let missing = missing.expect("no CPU has every ISA");
        let err = missing.require().unwrap_err();
        assert!(err.to_string().contains("lacks"), "{err}");
        assert!(set_isa(missing).is_err());
        assert_eq!(Isa::available().last(), Some(&Isa::Scalar));
    }
}
