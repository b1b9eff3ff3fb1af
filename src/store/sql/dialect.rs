//! What differs between the two databases the SQL store runs on: opening a pool (SQLite's pragmas,
//! PostgreSQL's size), bind parameters (`?` or `$1`), and the clauses PostgreSQL needs for several writers at once.

use std::collections::HashMap;
use std::sync::{LazyLock, Mutex};
use std::time::Duration;

use sqlx::any::{AnyConnectOptions, AnyPoolOptions};
use sqlx::{AnyPool, Executor, SqlSafeStr, SqlStr};

use crate::store::{StoreError, StoreResult};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dialect {
    /// One machine: WAL mode, one writer at a time, so no statement needs a row lock.
    Sqlite,
    /// Past one machine: several hosts write at once; claims lock rows with `FOR UPDATE SKIP LOCKED`.
    Postgres,
}

/// PostgreSQL statements by the address of their SQLite text: each is translated once.
static TRANSLATED: LazyLock<Mutex<HashMap<(usize, usize), &'static str>>> =
    LazyLock::new(|| Mutex::new(HashMap::new()));

impl Dialect {
    /// The database a URL names: `sqlite:` or `postgres:`/`postgresql:`.
    pub fn of_url(url: &str) -> Option<Dialect> {
        let scheme = url.split_once(':')?.0.to_ascii_lowercase();
        match scheme.as_str() {
            "sqlite" => Some(Dialect::Sqlite),
            "postgres" | "postgresql" => Some(Dialect::Postgres),
            _ => None,
        }
    }

    /// A statement written for SQLite, as this database takes it. PostgreSQL numbers its bind parameters
    /// (`$1`) where SQLite takes `?`, and runs the clauses written as `/*pg ...*/` comments, which SQLite
    /// skips: the row locks several writers need and SQLite's single writer makes needless.
    pub fn sql(self, text: &'static str) -> SqlStr {
        match self {
            Dialect::Sqlite => text.into_sql_str(),
            Dialect::Postgres => {
                let key = (text.as_ptr() as usize, text.len());
                let mut cache = TRANSLATED.lock().unwrap_or_else(|e| e.into_inner());
                // Leaked once per distinct statement: the statements are the program's literals.
                let pg = *cache
                    .entry(key)
                    .or_insert_with(|| Box::leak(to_postgres(text).into_boxed_str()));
                pg.into_sql_str()
            }
        }
    }

    /// Opens a pool on `url` (creating a SQLite file that is missing) and applies the migrations.
    pub async fn connect(self, url: &str) -> StoreResult<AnyPool> {
        sqlx::any::install_default_drivers();
        let options: AnyConnectOptions = match self {
            Dialect::Sqlite => sqlite_url(url).parse()?,
            Dialect::Postgres => url.parse()?,
        };
        let pool = match self {
            Dialect::Sqlite => {
                AnyPoolOptions::new()
                    .max_connections(8)
                    .after_connect(|conn, _| {
                        Box::pin(async move {
                            // WAL + NORMAL loses nothing on a process crash (kill -9); only an OS crash can
                            // lose the last transactions, which the reaper and retries then redo.
                            conn.execute(sqlx::raw_sql(
                                "PRAGMA journal_mode = WAL; PRAGMA synchronous = NORMAL; \
                                 PRAGMA busy_timeout = 10000; PRAGMA foreign_keys = ON;",
                            ))
                            .await?;
                            Ok(())
                        })
                    })
                    .connect_with(options)
                    .await?
            }
            // The API host's short requests each take one connection for one or two statements.
            Dialect::Postgres => {
                AnyPoolOptions::new()
                    .max_connections(16)
                    .acquire_timeout(Duration::from_secs(10))
                    .connect_with(options)
                    .await?
            }
        };
        super::super::migrations::migrator(self).run(&pool).await?;
        Ok(pool)
    }
}

/// A SQLite URL that creates its file when missing, as the store always has.
fn sqlite_url(url: &str) -> String {
    let has_mode = url
        .split_once('?')
        .is_some_and(|(_, q)| q.split('&').any(|p| p.starts_with("mode=")));
    match (has_mode, url.contains('?')) {
        (true, _) => url.to_string(),
        (false, true) => format!("{url}&mode=rwc"),
        (false, false) => format!("{url}?mode=rwc"),
    }
}

/// The SQLite URL of a file path, escaped as a URL path is.
pub fn sqlite_file_url(path: &std::path::Path) -> StoreResult<String> {
    let abs = std::path::absolute(path).map_err(StoreError::io(path))?;
    let url = url::Url::from_file_path(&abs).map_err(|_| StoreError::Url(abs.display().to_string()))?;
    Ok(format!("sqlite://{}", url.path()))
}

/// `?` to `$n` outside quoted strings, and `/*pg clause*/` to `clause`.
fn to_postgres(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 16);
    let mut n = 0;
    let mut quoted = false;
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if !quoted && rest.starts_with("/*pg ") {
            let body = &rest[5..];
            let end = body.find("*/").unwrap_or(body.len());
            out.push_str(&to_postgres_numbered(&body[..end], &mut n));
            rest = body.get(end + 2..).unwrap_or("");
            continue;
        }
        match c {
            '\'' => {
                quoted = !quoted;
                out.push(c);
            }
            '?' if !quoted => {
                n += 1;
                out.push_str(&format!("${n}"));
            }
            _ => out.push(c),
        }
        rest = &rest[c.len_utf8()..];
    }
    out
}

/// Bind parameters inside a `/*pg*/` clause continue the statement's numbering.
fn to_postgres_numbered(clause: &str, n: &mut usize) -> String {
    let mut out = String::with_capacity(clause.len());
    for c in clause.chars() {
        if c == '?' {
            *n += 1;
            out.push_str(&format!("${n}"));
        } else {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bind_parameters_are_numbered_outside_strings_and_pg_clauses_run() {
        assert_eq!(
            to_postgres(
                "SELECT a FROM t WHERE b = ? AND c = '?' AND d IN (SELECT d FROM u LIMIT ? /*pg FOR UPDATE SKIP LOCKED*/) AND e = ?"
            ),
            "SELECT a FROM t WHERE b = $1 AND c = '?' AND d IN (SELECT d FROM u LIMIT $2 FOR UPDATE SKIP LOCKED) AND e = $3"
        );
        assert_eq!(
            to_postgres("x /*pg AND y = ?*/ AND z = ?"),
            "x AND y = $1 AND z = $2"
        );
        // The same statement comes back translated the same, from the cache.
        let s: &'static str = "UPDATE t SET a = ? WHERE b = ?";
        assert_eq!(
            Dialect::Postgres.sql(s).as_str(),
            "UPDATE t SET a = $1 WHERE b = $2"
        );
        assert_eq!(
            Dialect::Postgres.sql(s).as_str(),
            "UPDATE t SET a = $1 WHERE b = $2"
        );
        assert_eq!(Dialect::Sqlite.sql(s).as_str(), s);
    }

    #[test]
    fn urls_name_their_database_and_sqlite_files_are_created() {
        assert_eq!(Dialect::of_url("sqlite:///tmp/x.db"), Some(Dialect::Sqlite));
        assert_eq!(Dialect::of_url("postgres://u@h/db"), Some(Dialect::Postgres));
        assert_eq!(Dialect::of_url("postgresql://u@h/db"), Some(Dialect::Postgres));
        assert_eq!(Dialect::of_url("mysql://u@h/db"), None);
        assert_eq!(Dialect::of_url("recmv.db"), None);
        assert_eq!(sqlite_url("sqlite://a.db"), "sqlite://a.db?mode=rwc");
        assert_eq!(sqlite_url("sqlite://a.db?mode=ro"), "sqlite://a.db?mode=ro");
        assert_eq!(
            sqlite_url("sqlite://a.db?cache=shared"),
            "sqlite://a.db?cache=shared&mode=rwc"
        );
        let url = sqlite_file_url(std::path::Path::new("/tmp/a b/c#d.db")).unwrap();
        assert_eq!(url, "sqlite:///tmp/a%20b/c%23d.db");
    }
}
