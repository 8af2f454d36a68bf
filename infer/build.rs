//! Bakes a checkpoint into `zm-infer-embedded`: when `ZM_EMBED_CHECKPOINT` names a project
//! checkpoint directory at build time, `$OUT_DIR/embedded_checkpoint.rs` includes its
//! `config.json` and `model.bpk`; otherwise it declares that none is baked in.

use std::path::{Path, PathBuf};

fn main() {
    println!("cargo:rerun-if-env-changed=ZM_EMBED_CHECKPOINT");
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let code = match std::env::var_os("ZM_EMBED_CHECKPOINT") {
        Some(dir) => baked(Path::new(&dir)),
        None => "pub const CHECKPOINT: Option<(&str, &[u8])> = None;\n".to_owned(),
    };
    std::fs::write(out.join("embedded_checkpoint.rs"), code).expect("write embedded_checkpoint.rs");
}

fn baked(dir: &Path) -> String {
    let dir = dir.canonicalize().unwrap_or_else(|e| {
        panic!("ZM_EMBED_CHECKPOINT={}: {e}", dir.display());
    });
    let config = dir.join("config.json");
    let weights = dir.join("model.bpk");
    for file in [&config, &weights] {
        assert!(
            file.is_file(),
            "ZM_EMBED_CHECKPOINT={}: no {} (a project checkpoint is needed)",
            dir.display(),
            file.display()
        );
        println!("cargo:rerun-if-changed={}", file.display());
    }
    // `include_bytes!` data is only byte-aligned; the tensors are zero-copy windows into it, so
    // the bytes sit in a 256-byte aligned wrapper (f32 views need 4, SIMD loads more).
    format!(
        "#[repr(C, align(256))]\n\
         pub struct Aligned<B: ?Sized>(pub B);\n\
         pub static WEIGHTS: &Aligned<[u8]> = &Aligned(*include_bytes!({:?}));\n\
         pub const CHECKPOINT: Option<(&str, &[u8])> = Some((include_str!({:?}), &WEIGHTS.0));\n\
         pub const SOURCE: &str = {:?};\n",
        weights.display().to_string(),
        config.display().to_string(),
        dir.display().to_string()
    )
}
