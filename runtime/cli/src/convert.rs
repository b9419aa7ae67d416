//! `unicorrn convert IN OUT`: the official checkpoint to safetensors, written so that OUT
//! is never left half-written and never changes what kind of file it is.
//!
//! - **OUT absent, or a regular file:** the safetensors file is written next to it under a
//!   temporary name and renamed over OUT when complete, so a reader sees the old file or
//!   the new one, never a part. A new file gets the usual permissions (`0666` less the
//!   umask); a replaced file keeps its own.
//! - **OUT a symbolic link:** followed. The file it points to is replaced as above (in its
//!   own directory) and the link stays a link. A link to nothing is refused.
//! - **OUT a directory, a device, a FIFO or a socket:** refused by name and left alone. It
//!   is never replaced by a regular file (as root, `convert x.pth /dev/full` used to do
//!   exactly that).

use std::fs::{self, OpenOptions, Permissions};
use std::io::ErrorKind;
use std::path::{Path, PathBuf};

use std::collections::BTreeSet;

use unicorrn_model::{
    LoadOptions, Precision, PthCheckpoint, PthError, UniCorrn, convert_pth_to_safetensors_with,
};

use crate::CliError;
use crate::args::ConvertArgs;
use crate::progress::step;
use crate::run::Context;

/// Where the converted file goes, decided before anything is read.
#[derive(Debug, PartialEq, Eq)]
pub struct Destination {
    /// The regular file to create or replace (OUT, or the file an OUT link points to).
    pub file: PathBuf,
    /// The permissions of the file being replaced; `None` for a new file.
    pub keep: Option<Permissions>,
}

/// What kind of file `meta` describes, for a refusal.
fn kind(meta: &fs::Metadata) -> &'static str {
    let t = meta.file_type();
    if t.is_dir() {
        return "a directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt as _;
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    "not a regular file"
}

/// Decides where `out` is written (see the module documentation for the rules).
///
/// # Errors
/// A failure naming `out` (and its link target) when it is not a regular file, a link to
/// nothing, or cannot be inspected.
pub fn destination(out: &Path) -> Result<Destination, CliError> {
    let refuse = |what: String| {
        CliError::new(format!(
            "convert: the output {} is {what}; refusing to replace it (give a regular file \
             or a new path)",
            out.display()
        ))
    };
    let meta = match fs::symlink_metadata(out) {
        Err(e) if e.kind() == ErrorKind::NotFound => {
            return Ok(Destination {
                file: out.to_path_buf(),
                keep: None,
            });
        }
        Err(e) => {
            return Err(CliError::new(format!(
                "convert: cannot inspect the output {}: {e}",
                out.display()
            )));
        }
        Ok(meta) => meta,
    };
    if meta.file_type().is_symlink() {
        // Follow the link: the file it names is the one to replace.
        let target = fs::canonicalize(out).map_err(|e| {
            let link = fs::read_link(out).map_or_else(|_| "?".into(), |p| p.display().to_string());
            refuse(format!(
                "a symbolic link to {link}, which cannot be followed ({e})"
            ))
        })?;
        let target_meta = fs::metadata(&target).map_err(|e| {
            CliError::new(format!(
                "convert: cannot inspect {} (the target of {}): {e}",
                target.display(),
                out.display()
            ))
        })?;
        if !target_meta.is_file() {
            return Err(refuse(format!(
                "a symbolic link to {}, {}",
                target.display(),
                kind(&target_meta)
            )));
        }
        return Ok(Destination {
            file: target,
            keep: Some(target_meta.permissions()),
        });
    }
    if !meta.is_file() {
        return Err(refuse(kind(&meta).to_owned()));
    }
    Ok(Destination {
        file: out.to_path_buf(),
        keep: Some(meta.permissions()),
    })
}

/// A temporary file removed on drop unless it was renamed into place.
struct Temporary(Option<PathBuf>);

impl Drop for Temporary {
    fn drop(&mut self) {
        if let Some(path) = self.0.take() {
            // Best effort: the conversion already failed, and that error is what is reported.
            let _ = fs::remove_file(path);
        }
    }
}

/// Converts `input` into `dest.file` through a temporary file in the same directory.
///
/// # Errors
/// A failure naming the input (malformed checkpoint) or the output (cannot be written).
pub fn convert_into(
    input: &Path,
    out: &Path,
    dest: &Destination,
    bf16_keys: &BTreeSet<String>,
) -> Result<unicorrn_model::ConvertReport, CliError> {
    let cannot_write = |what: &dyn std::fmt::Display| {
        CliError::new(format!("convert: cannot write {}: {what}", out.display()))
    };
    let name = dest
        .file
        .file_name()
        .ok_or_else(|| cannot_write(&"the path names no file"))?;
    let dir = match dest.file.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let tmp_path = dir.join(format!(
        ".{}.{}.partial",
        name.to_string_lossy(),
        std::process::id()
    ));
    // Created here first, so that the kernel gives it the mode a new file gets in this
    // directory (0666 less the umask); the serialiser's own temporary file is 0600.
    let placeholder = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp_path)
        .map_err(|e| {
            cannot_write(&format_args!(
                "cannot create the temporary file {}: {e}",
                tmp_path.display()
            ))
        })?;
    let mut tmp = Temporary(Some(tmp_path.clone()));
    let new_mode = placeholder
        .metadata()
        .map_err(|e| cannot_write(&e))?
        .permissions();
    drop(placeholder);
    let report =
        convert_pth_to_safetensors_with(input, &tmp_path, bf16_keys).map_err(|e| match e {
            PthError::Write { problem, .. } => cannot_write(&problem),
            other => CliError::new(format!("{}: {other}", input.display())),
        })?;
    let mode = dest.keep.clone().unwrap_or(new_mode);
    fs::set_permissions(&tmp_path, mode).map_err(|e| cannot_write(&e))?;
    fs::rename(&tmp_path, &dest.file).map_err(|e| cannot_write(&e))?;
    tmp.0 = None;
    Ok(report)
}

/// The keys a bf16 model of the config `a` names packs, from a bf16 load of `input` (which
/// also checks that the checkpoint fits the config).
fn bf16_keys(a: &ConvertArgs) -> Result<BTreeSet<String>, CliError> {
    let (config, config_name) = crate::model::resolve_config(&a.network)?;
    let source = PthCheckpoint::open(&a.input)
        .map_err(|e| CliError::new(format!("{}: {e}", a.input.display())))?;
    // Packing is the same on every backend; the portable one runs everywhere.
    let options = LoadOptions {
        precision: Precision::Bf16,
        bf16_backend: Some(unicorrn_model::Bf16Backend::Portable),
    };
    let (_, report) = UniCorrn::load_with(&config, &source, &options).map_err(|e| {
        CliError::new(format!(
            "convert --dtype bf16: the weights {} do not fit the config {config_name}: {e}",
            a.input.display()
        ))
    })?;
    Ok(report.packed.into_iter().collect())
}

/// `unicorrn convert IN OUT`.
///
/// # Errors
/// [`CliError`] for a malformed input or an output that is refused or cannot be written.
pub fn run(ctx: &Context, a: &ConvertArgs) -> Result<(), CliError> {
    // Decided before the (long) read, so that a refused output costs nothing.
    let dest = destination(&a.output)?;
    let keys = match a.dtype {
        crate::model::PrecisionArg::F32 => BTreeSet::new(),
        crate::model::PrecisionArg::Bf16 => {
            let (keys, _) = step(
                format!(
                    "finding the weights a bf16 model packs in {}",
                    a.input.display()
                ),
                ctx.verbosity,
                || bf16_keys(a),
            );
            keys?
        }
    };
    let (report, _) = step(
        format!("converting {}", a.input.display()),
        ctx.verbosity,
        || convert_into(&a.input, &a.output, &dest, &keys),
    );
    let report = report?;
    ctx.say(format!(
        "wrote {} tensors ({} parameters{}) to {}{}",
        report.tensors,
        report.parameters,
        if report.bf16.is_empty() {
            String::new()
        } else {
            format!("; {} weights in bf16", report.bf16.len())
        },
        a.output.display(),
        if report.stripped_module_prefix {
            "; stripped the `module.` prefix"
        } else {
            ""
        }
    ));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(label: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "unicorrn-convert-unit-{}-{label}",
            std::process::id()
        ));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).expect("scratch dir");
        dir
    }

    #[test]
    fn destinations_by_kind() {
        let dir = scratch("kinds");
        let new = dir.join("new.safetensors");
        assert_eq!(
            destination(&new).expect("absent"),
            Destination {
                file: new.clone(),
                keep: None
            }
        );
        fs::write(&new, b"old").expect("write");
        let d = destination(&new).expect("regular");
        assert_eq!(d.file, new);
        assert!(d.keep.is_some());
        let e = destination(&dir).expect_err("a directory");
        assert!(e.message.contains("is a directory"), "{}", e.message);
        assert!(e.message.contains(&dir.display().to_string()));
        #[cfg(unix)]
        {
            let link = dir.join("link.safetensors");
            std::os::unix::fs::symlink(&new, &link).expect("symlink");
            let d = destination(&link).expect("a link to a regular file");
            assert_eq!(d.file, fs::canonicalize(&new).expect("canonical"));
            let dangling = dir.join("dangling");
            std::os::unix::fs::symlink(dir.join("nothing"), &dangling).expect("symlink");
            let e = destination(&dangling).expect_err("a link to nothing");
            assert!(e.message.contains("symbolic link"), "{}", e.message);
            let e = destination(Path::new("/dev/null")).expect_err("a device");
            assert!(e.message.contains("character device"), "{}", e.message);
        }
        let _ = fs::remove_dir_all(&dir);
    }
}
