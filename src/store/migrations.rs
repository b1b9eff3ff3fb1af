//! The store's schema migrations, one list per database (`migrations/sqlite/`, `migrations/postgres/`),
//! embedded at build time. Not `sqlx::migrate!`: its proc macro pulls a second SQLite build into every compile.

use std::borrow::Cow;

use sqlx::SqlSafeStr;
use sqlx::migrate::{Migration, MigrationType, Migrator};

use super::sql::Dialect;

/// `(version, description, sql)` of each file in `migrations/sqlite/`, named `<version>_<description>.sql`.
const SQLITE: &[(i64, &str, &str)] = &[
    (1, "queue", include_str!("../../migrations/sqlite/1_queue.sql")),
    (
        2,
        "capture retention",
        include_str!("../../migrations/sqlite/2_capture_retention.sql"),
    ),
    (
        3,
        "webhooks",
        include_str!("../../migrations/sqlite/3_webhooks.sql"),
    ),
];

/// The same versions in PostgreSQL's types (`migrations/postgres/`).
const POSTGRES: &[(i64, &str, &str)] = &[
    (1, "queue", include_str!("../../migrations/postgres/1_queue.sql")),
    (
        2,
        "capture retention",
        include_str!("../../migrations/postgres/2_capture_retention.sql"),
    ),
    (
        3,
        "webhooks",
        include_str!("../../migrations/postgres/3_webhooks.sql"),
    ),
];

fn files(dialect: Dialect) -> &'static [(i64, &'static str, &'static str)] {
    match dialect {
        Dialect::Sqlite => SQLITE,
        Dialect::Postgres => POSTGRES,
    }
}

/// The migrator of a database; checksums are those `sqlx::migrate!` stored, so older databases still open.
pub fn migrator(dialect: Dialect) -> Migrator {
    Migrator::with_migrations(
        files(dialect)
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

    /// Every file of each database's folder is embedded, with the version and description its name gives,
    /// and both databases have the same versions.
    #[test]
    fn every_migration_file_is_embedded() {
        for (dialect, folder) in [(Dialect::Sqlite, "sqlite"), (Dialect::Postgres, "postgres")] {
            let dir = format!("{}/migrations/{folder}", env!("CARGO_MANIFEST_DIR"));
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
            let embedded: Vec<(i64, String)> = files(dialect)
                .iter()
                .map(|&(v, d, _)| (v, d.to_string()))
                .collect();
            assert_eq!(named, embedded, "{folder}");
        }
        let versions = |d| files(d).iter().map(|&(v, _, _)| v).collect::<Vec<_>>();
        assert_eq!(versions(Dialect::Sqlite), versions(Dialect::Postgres));
    }

    /// The checksum is SHA-384 of the file, as the macro computed it for databases created before.
    #[test]
    fn checksums_are_sha384_of_the_files() {
        use sha2::{Digest, Sha384};
        for dialect in [Dialect::Sqlite, Dialect::Postgres] {
            let m = migrator(dialect);
            for (migration, &(_, _, sql)) in m.iter().zip(files(dialect)) {
                assert_eq!(
                    migration.checksum.as_ref(),
                    Sha384::digest(sql.as_bytes()).as_slice()
                );
            }
        }
    }
}
