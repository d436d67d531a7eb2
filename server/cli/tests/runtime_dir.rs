//! A render on the real binary with `XDG_RUNTIME_DIR` unset, and set to a directory others
//! may enter, prints no `XDG_RUNTIME_DIR is invalid` warning (the binary points the variable
//! at a private directory of its own before the GPU starts) and still renders.

use std::process::Command;

fn render_stderr(xdg: Option<&str>) -> String {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let out_dir = std::env::temp_dir().join(format!("rigstream-xdg-{}", std::process::id()));
    std::fs::create_dir_all(&out_dir).unwrap();
    let png = out_dir.join(format!("fox-{}.png", xdg.is_some()));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_rigstream"));
    cmd.args(["render", "assets/Fox.glb", "--size", "64x64", "--out"])
        .arg(&png)
        .current_dir(root)
        .env_remove("XDG_RUNTIME_DIR");
    if let Some(dir) = xdg {
        cmd.env("XDG_RUNTIME_DIR", dir);
    }
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{stderr}");
    assert!(png.exists(), "the frame was written");
    stderr
}

#[test]
fn renders_print_no_runtime_dir_warning_when_the_variable_is_unset_or_unusable() {
    assert!(!render_stderr(None).contains("XDG_RUNTIME_DIR"));
    // World-enterable: the Vulkan loader's probes would refuse it.
    let open = std::env::temp_dir().join(format!("rigstream-xdg-open-{}", std::process::id()));
    std::fs::create_dir_all(&open).unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o777)).unwrap();
    }
    assert!(!render_stderr(Some(open.to_str().unwrap())).contains("XDG_RUNTIME_DIR"));
}
