//! The PostgreSQL fixture: a schema of its own per test on the server of
//! `MESHDEPLOY_TEST_DATABASE_URL` (`.ci/run` sets it to the local server), created and
//! migrated before the test's servers start, dropped at its end. Without the variable a
//! test is skipped with a message, except under CI (`CI` set), where that is an error.

use meshdeploy::store::PostgresStore;

/// A schema of its own on the test database.
pub struct TestDatabase {
    /// The database's URL, as given.
    pub url: String,
    /// The test's schema.
    pub schema: String,
}

impl TestDatabase {
    /// A fresh schema, created and migrated; `None` (the test skips) when no database is
    /// configured outside CI.
    pub async fn create() -> Option<TestDatabase> {
        let url = super::configured("MESHDEPLOY_TEST_DATABASE_URL", "PostgreSQL test skipped")?;
        let schema = format!("meshdeploy_test_{}", uuid::Uuid::new_v4().simple());
        PostgresStore::connect(&url, Some(&schema))
            .await
            .expect("creating the test schema");
        Some(TestDatabase { url, schema })
    }

    /// The URL for a server on this schema: every connection's `search_path` is set to
    /// it (`options=-c search_path=...`).
    pub fn server_url(&self) -> String {
        let sep = if self.url.contains('?') { '&' } else { '?' };
        format!(
            "{}{sep}options=-c%20search_path%3D{}",
            self.url, self.schema
        )
    }

    /// A store on this schema.
    pub async fn store(&self) -> PostgresStore {
        PostgresStore::connect(&self.url, Some(&self.schema))
            .await
            .expect("connecting to the test schema")
    }

    /// Drops the schema.
    pub async fn drop(self) {
        PostgresStore::drop_schema(&self.url, &self.schema)
            .await
            .expect("dropping the test schema");
    }
}
