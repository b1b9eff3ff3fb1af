//! The store's schema migrations, embedded at build time and resolved at run time.
//! Not `sqlx::migrate!`: its proc macro pulls a second SQLite build into every compile for no gain.

use std::borrow::Cow;

use sqlx::SqlSafeStr;
use sqlx::migrate::{Migration, MigrationType, Migrator};

/// `(version, description, sql)` of each file in `migrations/`, named `<version>_<description>.sql`.
const FILES: &[(i64, &str, &str)] = &[
    (1, "queue", include_str!("../../migrations/1_queue.sql")),
    (
        2,
        "capture retention",
        include_str!("../../migrations/2_capture_retention.sql"),
    ),
    (3, "webhooks", include_str!("../../migrations/3_webhooks.sql")),
];

/// The migrator over [`FILES`]; checksums are those `sqlx::migrate!` stored, so older databases still open.
pub fn migrator() -> Migrator {
    Migrator::with_migrations(
        FILES
            .iter()
            .map(|&(version, description, sql)| {
                Migration::new(
                    version,
                    Cow::Borrowed(description),
                    MigrationType::Simple,
                    sql.into_sql_str(),
                    false,
                )
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every file in `migrations/` is embedded, with the version and description its name gives.
    #[test]
    fn every_migration_file_is_embedded() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/migrations");
        let mut named: Vec<(i64, String)> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .map(|name| {
                let stem = name.strip_suffix(".sql").unwrap().to_string();
                let (version, description) = stem.split_once('_').unwrap();
                (version.parse().unwrap(), description.replace('_', " "))
            })
            .collect();
        named.sort();
        let embedded: Vec<(i64, String)> = FILES.iter().map(|&(v, d, _)| (v, d.to_string())).collect();
        assert_eq!(named, embedded);
    }

    /// The checksum is SHA-384 of the file, as the macro computed it for databases created before.
    #[test]
    fn checksums_are_sha384_of_the_files() {
        use sha2::{Digest, Sha384};
        let m = migrator();
        for (migration, &(_, _, sql)) in m.iter().zip(FILES) {
            assert_eq!(
                migration.checksum.as_ref(),
                Sha384::digest(sql.as_bytes()).as_slice()
            );
        }
    }
}
