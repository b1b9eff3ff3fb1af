//! Test support, for this crate's tests and the integration tests: a fresh database of each kind (a SQLite
//! file, a PostgreSQL schema dropped after) and a real S3-compatible server on loopback (moto, from PyPI).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::{SqlStore, StoreResult};

/// The PostgreSQL the tests use: `RECMV_TEST_POSTGRES`, else the one CI and the development machines run.
pub fn postgres_url() -> String {
    std::env::var("RECMV_TEST_POSTGRES").unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".into())
}

/// One test's own database: a SQLite file in a temporary folder, or a PostgreSQL schema of its own.
pub struct TestDatabase {
    /// `sqlite` or `postgres`, for assertion messages.
    pub name: &'static str,
    /// What `recmv serve --database-url` takes to use this database.
    pub url: String,
    dir: Option<PathBuf>,
    schema: Option<String>,
}

impl TestDatabase {
    pub fn sqlite() -> TestDatabase {
        let dir = std::env::temp_dir().join(format!("recmv-test-db-{}", uuid::Uuid::new_v4().simple()));
        let _ = std::fs::create_dir_all(&dir);
        TestDatabase {
            name: "sqlite",
            url: format!("sqlite://{}", dir.join("t.db").display()),
            dir: Some(dir),
            schema: None,
        }
    }

    /// A new schema in the test PostgreSQL; every connection of the URL has it as its search path.
    pub async fn postgres() -> StoreResult<TestDatabase> {
        let schema = format!("t_{}", uuid::Uuid::new_v4().simple());
        let base = postgres_url();
        let admin = sqlx::postgres::PgPool::connect(&base).await?;
        sqlx::query(sqlx::AssertSqlSafe(format!("CREATE SCHEMA {schema}")))
            .execute(&admin)
            .await?;
        admin.close().await;
        let sep = if base.contains('?') { '&' } else { '?' };
        Ok(TestDatabase {
            name: "postgres",
            url: format!("{base}{sep}options=-c%20search_path%3D{schema}"),
            dir: None,
            schema: Some(schema),
        })
    }

    /// Both kinds, SQLite first: every store test runs against each.
    pub async fn both() -> Vec<TestDatabase> {
        let pg = TestDatabase::postgres()
            .await
            .unwrap_or_else(|e| panic!("the test PostgreSQL at {} is not usable: {e}", postgres_url()));
        vec![TestDatabase::sqlite(), pg]
    }

    pub async fn open(&self) -> SqlStore {
        SqlStore::open(&self.url)
            .await
            .unwrap_or_else(|e| panic!("opening the {} test database: {e}", self.name))
    }
}

impl Drop for TestDatabase {
    fn drop(&mut self) {
        if let Some(dir) = &self.dir {
            let _ = std::fs::remove_dir_all(dir);
        }
        if let Some(schema) = self.schema.take() {
            // Drop may run inside a runtime, which cannot block on another: a thread of its own does.
            let dropped = std::thread::spawn(move || {
                let rt = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()?;
                rt.block_on(async {
                    let admin = sqlx::postgres::PgPool::connect(&postgres_url()).await?;
                    sqlx::query(sqlx::AssertSqlSafe(format!("DROP SCHEMA {schema} CASCADE")))
                        .execute(&admin)
                        .await?;
                    admin.close().await;
                    Ok::<(), sqlx::Error>(())
                })
                .map_err(std::io::Error::other)
            })
            .join();
            if !matches!(dropped, Ok(Ok(()))) {
                eprintln!("dropping a test schema failed: {dropped:?}");
            }
        }
    }
}

/// moto's S3 server on a loopback port, with one bucket; stopped when dropped.
pub struct S3Server {
    child: Child,
    pub endpoint: String,
    pub bucket: String,
}

impl S3Server {
    /// Installs moto (once, `scripts/s3/venv.sh`), starts it and creates the bucket `recmv-test`.
    pub fn start() -> std::io::Result<S3Server> {
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/s3/venv.sh");
        let out = Command::new("bash")
            .arg(script)
            .stderr(Stdio::inherit())
            .output()?;
        if !out.status.success() {
            return Err(std::io::Error::other(format!("{script} failed: {}", out.status)));
        }
        let moto = String::from_utf8_lossy(&out.stdout).trim().to_string();
        let port = TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
        let child = Command::new(&moto)
            .args(["-H", "127.0.0.1", "-p", &port.to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?;
        let mut server = S3Server {
            child,
            endpoint: format!("http://127.0.0.1:{port}"),
            bucket: "recmv-test".into(),
        };
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            match server.request("PUT", &format!("/{}", server.bucket)) {
                Ok(200) => return Ok(server),
                Ok(code) => return Err(std::io::Error::other(format!("creating the bucket: HTTP {code}"))),
                Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(100)),
                Err(e) => {
                    let _ = server.child.kill();
                    return Err(e);
                }
            }
        }
    }

    /// One plain HTTP request to the server; its status code. moto takes unsigned requests.
    fn request(&self, method: &str, path: &str) -> std::io::Result<u16> {
        let addr = self.endpoint.trim_start_matches("http://");
        let mut s = TcpStream::connect(addr)?;
        s.set_read_timeout(Some(Duration::from_secs(10)))?;
        write!(
            s,
            "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
        )?;
        let mut line = String::new();
        BufReader::new(&mut s).read_line(&mut line)?;
        let mut rest = Vec::new();
        let _ = s.read_to_end(&mut rest);
        line.split_whitespace()
            .nth(1)
            .and_then(|c| c.parse().ok())
            .ok_or_else(|| std::io::Error::other(format!("not an HTTP answer: {line:?}")))
    }

    /// The object store URL of `prefix` in the bucket.
    pub fn url(&self, prefix: &str) -> String {
        format!("s3://{}/{prefix}", self.bucket)
    }

    /// The AWS settings a client of this server needs, as environment variables.
    pub fn env(&self) -> Vec<(String, String)> {
        [
            ("AWS_ENDPOINT", self.endpoint.as_str()),
            ("AWS_ACCESS_KEY_ID", "test"),
            ("AWS_SECRET_ACCESS_KEY", "test"),
            ("AWS_REGION", "us-east-1"),
            ("AWS_ALLOW_HTTP", "true"),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
    }
}

impl Drop for S3Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
