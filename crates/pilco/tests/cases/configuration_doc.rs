//! `docs/configuration.md` lists every key a config can hold: the keys of
//! the default config and of every shipped config (each written out with
//! all its values, as a run's resolved `config.toml` is) must each be named
//! there as `` `section.key` ``.

use std::collections::BTreeSet;

use pilco::RunConfig;

/// The dotted paths of every value in `table` (tables are walked; arrays
/// and values are leaves).
fn key_paths(prefix: &str, table: &toml::Table, out: &mut BTreeSet<String>) {
    for (k, v) in table {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(t) => key_paths(&path, t, out),
            _ => {
                out.insert(path);
            }
        }
    }
}

#[test]
fn every_key_of_the_default_and_the_shipped_configs_is_documented() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let doc = std::fs::read_to_string(root.join("docs/configuration.md")).expect("docs/configuration.md");
    let mut configs = vec![("default".to_string(), RunConfig::default())];
    for entry in std::fs::read_dir(root.join("configs")).expect("configs/") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            let text = std::fs::read_to_string(&path).expect("config");
            // Parsed without validation: a Gymnasium config's checks start Python.
            let config: RunConfig = toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            configs.push((path.display().to_string(), config));
        }
    }
    let mut missing = BTreeSet::new();
    for (name, config) in &configs {
        let written = config.to_toml().unwrap_or_else(|e| panic!("{name}: {e}"));
        let table: toml::Table = toml::from_str(&written).expect("written config parses");
        let mut paths = BTreeSet::new();
        key_paths("", &table, &mut paths);
        for p in paths {
            if !doc.contains(&format!("`{p}`")) {
                missing.insert(p);
            }
        }
    }
    assert!(
        missing.is_empty(),
        "docs/configuration.md does not name these keys:\n{}",
        missing.into_iter().collect::<Vec<_>>().join("\n")
    );
}
