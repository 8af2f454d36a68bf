//! The PyTorch peer's venv (`../shared/ref/setup.sh`), for tests that check against PyTorch or
//! LeRobot themselves.
//!
//! The venv is `ZM_REF_VENV`, else `${XDG_CACHE_HOME:-$HOME/.cache}/zm-ref-venv`. A test without
//! it skips and says so; with `ZM_REF_VENV` set (CI sets it when the venv was made) a venv that
//! cannot run the test is a failure, so CI cannot pass on a skip it could have run.

use std::path::PathBuf;
use std::process::Command;

/// The venv's python, once `import {imports}` succeeds in it; otherwise why not.
pub fn python(imports: &str) -> Result<PathBuf, String> {
    let venv = match std::env::var_os("ZM_REF_VENV") {
        Some(v) => PathBuf::from(v),
        None => {
            let cache = std::env::var_os("XDG_CACHE_HOME")
                .map(PathBuf::from)
                .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
                .ok_or("neither XDG_CACHE_HOME nor HOME is set")?;
            cache.join("zm-ref-venv")
        }
    };
    let python = venv.join("bin/python");
    let usable = Command::new(&python)
        .args(["-c", &format!("import {imports}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if usable {
        Ok(python)
    } else {
        Err(format!(
            "no venv that imports {imports} at {} (make one with ../shared/ref/setup.sh)",
            venv.display()
        ))
    }
}

/// [`python`], or `None` after recording the skip; a panic when `ZM_REF_VENV` is set.
pub fn python_or_skip(test: &str, imports: &str) -> Option<PathBuf> {
    match python(imports) {
        Ok(p) => Some(p),
        Err(why) if std::env::var_os("ZM_REF_VENV").is_some() => {
            panic!("ZM_REF_VENV is set, but: {why}")
        }
        Err(why) => {
            crate::skip(test, &why);
            None
        }
    }
}
