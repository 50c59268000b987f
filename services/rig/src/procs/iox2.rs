//! iceoryx2's own tools on a run (`iox2 service list`, `details`, `hz`, `record`, ...): every
//! run folder of a run through the processes gets `config/iceoryx2.toml`, the iceoryx2
//! configuration every process of the run uses (`ipc_types::rig_config`: the run's prefix
//! and this user's root folder), serialised by iceoryx2's own `Config` type. iceoryx2 reads
//! `config/iceoryx2.toml` from the working directory first, so `cd RUN_DIR && iox2 service
//! list` sees the run with no hand edit.

use std::path::{Path, PathBuf};

use anyhow::Context;
use iceoryx2::config::Config;

/// Where iceoryx2 looks for a project-local configuration, relative to the working
/// directory (iceoryx2 0.10: `config/iceoryx2.toml`, before the user's and the system's).
pub const IOX2_CONFIG_FILE: &str = "config/iceoryx2.toml";

/// Writes `config` (the run's iceoryx2 configuration) to `<dir>/config/iceoryx2.toml` and
/// returns the file.
pub fn write_iox2_config(dir: &Path, config: &Config) -> anyhow::Result<PathBuf> {
    let path = dir.join(IOX2_CONFIG_FILE);
    let text = toml::to_string(config).context("serialising the iceoryx2 configuration")?;
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).with_context(|| parent.display().to_string())?;
    }
    let head = "# The iceoryx2 configuration of this run (prefix and root folder), written by rig.\n\
                # iceoryx2's tools read it from the working directory: cd into this run folder and\n\
                # run e.g. `iox2 service list`. Valid while the run is alive.\n";
    std::fs::write(&path, format!("{head}{text}")).with_context(|| path.display().to_string())?;
    Ok(path)
}

/// The one-line recipe `rig run` prints: the prefix and how to point `iox2` at the run.
pub fn recipe(prefix: &str, dir: &Path) -> String {
    format!(
        "rig: iceoryx2 prefix {prefix}; iceoryx2's tools on this run: cd {} && iox2 service list",
        super::shell_quote(&dir.display().to_string())
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::{FilePath, SemanticString};

    #[test]
    fn the_written_file_reads_back_as_the_runs_configuration() {
        // Truth: iceoryx2's own loader (`Config::from_file`, what `iox2` uses) must give back
        // exactly the configuration the processes of the run build (`rig_config`).
        let dir = std::env::temp_dir().join(format!("iox2-config-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let prefix = ipc_types::owner::fresh_prefix("rig");
        let config = ipc_types::rig_config(&prefix).expect("config");
        let path = write_iox2_config(&dir, &config).expect("write");
        assert_eq!(path, dir.join("config/iceoryx2.toml"));
        let fp = FilePath::new(path.as_os_str().as_encoded_bytes()).expect("file path");
        let back = Config::from_file(&fp).expect("iceoryx2 reads it");
        assert_eq!(back, config);
        assert_eq!(back.global.prefix.to_string(), prefix);
        assert_eq!(
            back.global.root_path().to_string(),
            config.global.root_path().to_string()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
