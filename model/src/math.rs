//! The float functions `core` lacks. With `std` they are the standard library's, so a std
//! build computes exactly what it always has (the LeRobot parity figures depend on the
//! positional and step embeddings to the last bit); without it they are libm's, which agree to
//! within an ulp. `sqrt` is correctly rounded in both.

#[cfg(feature = "std")]
mod imp {
    pub fn sqrt(x: f64) -> f64 {
        x.sqrt()
    }
    pub fn sqrtf(x: f32) -> f32 {
        x.sqrt()
    }
    pub fn sin(x: f64) -> f64 {
        x.sin()
    }
    pub fn cos(x: f64) -> f64 {
        x.cos()
    }
    pub fn sinf(x: f32) -> f32 {
        x.sin()
    }
    pub fn cosf(x: f32) -> f32 {
        x.cos()
    }
    pub fn pow(x: f64, y: f64) -> f64 {
        x.powf(y)
    }
    pub fn ln(x: f64) -> f64 {
        x.ln()
    }
    pub fn expf(x: f32) -> f32 {
        x.exp()
    }
}

#[cfg(not(feature = "std"))]
mod imp {
    pub use libm::{cos, cosf, expf, pow, sin, sinf, sqrt, sqrtf};
    pub fn ln(x: f64) -> f64 {
        libm::log(x)
    }
}

pub(crate) use imp::{cos, cosf, expf, ln, pow, sin, sinf, sqrt, sqrtf};
