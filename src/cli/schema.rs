//! `eventpoint schema`: writes the JSON Schemas of the messages the daemon sends, one
//! file per key (`features.json`, ...), generated from the types subscribers get.

use std::path::PathBuf;

use anyhow::{Context, Result};
use eventpoint::sink::messages;

/// Arguments of `eventpoint schema`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder to write them to (the shipped copies are in docs/schemas).
    #[arg(long, default_value = "docs/schemas")]
    out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    for (key, schema) in messages::schemas() {
        let path = args.out.join(format!("{key}.json"));
        let text = serde_json::to_string_pretty(&schema)? + "\n";
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        println!("{} ({} on eventpoint/<camera>/{key})", path.display(), messages::encoding_schema(key));
    }
    Ok(())
}
