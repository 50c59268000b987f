//! The identity of a campaign's base scenario: a hash of its resolved TOML, so shard
//! folders and a resumed folder can be checked to belong to the same campaign.

use anyhow::Context;
use ipc_types::schema::{fnv1a64, FNV_OFFSET_BASIS};

use crate::scenario::Scenario;

/// Hash of a campaign's base scenario (FNV-1a of its resolved TOML with `runs` and `seed`
/// zeroed: those two are compared separately), as 16 hex digits.
pub fn scenario_hash(base: &Scenario) -> anyhow::Result<String> {
    let mut sc = base.clone();
    sc.dispersions.runs = 0;
    sc.dispersions.seed = 0;
    let text = toml::to_string(&sc).context("serialising the scenario")?;
    Ok(format!(
        "{:016x}",
        fnv1a64(FNV_OFFSET_BASIS, text.as_bytes())
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hash_is_fnv1a_64_and_unchanged_for_existing_campaign_folders() {
        // FNV-1a 64 reference vectors (the published test values of the algorithm).
        assert_eq!(fnv1a64(FNV_OFFSET_BASIS, b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(FNV_OFFSET_BASIS, b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(FNV_OFFSET_BASIS, b"foobar"), 0x8594_4171_f739_67e8);
        // The values `campaign.json` files written before the shared FNV-1a hold (computed
        // with the rig's former private copy of the same function).
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let mc = Scenario::load(&root.join("scenarios/mc.toml")).expect("mc.toml");
        assert_eq!(
            scenario_hash(&Scenario::default()).unwrap(),
            "77bd62fba41e19c7"
        );
        assert_eq!(scenario_hash(&mc).unwrap(), "e550947dc5892c5c");
        // Runs and seed are not part of it.
        let mut other = mc.clone();
        other.dispersions.runs += 1;
        other.dispersions.seed += 1;
        assert_eq!(scenario_hash(&other).unwrap(), "e550947dc5892c5c");
    }
}
