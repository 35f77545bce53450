//! `meshdeploy keys` on an SQLite store: a created key's token is printed once and stored
//! only as its SHA-256; `list` shows the key without it; `revoke` ends it; bad tenants and
//! scopes are refused naming the field.

use std::process::{Command, Output};

use sha2::{Digest, Sha256};

fn keys(database: &str, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_meshdeploy"))
        .arg("keys")
        .args(["--database", database])
        .args(args)
        .env_remove("MESHDEPLOY_DATABASE")
        .output()
        .expect("running meshdeploy keys")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn keys_are_created_listed_and_revoked_and_stored_as_hashes() {
    let dir = tempfile::tempdir().unwrap();
    let database = format!("sqlite:{}", dir.path().join("keys.db").display());
    let created = keys(
        &database,
        &["create", "--tenant", "lab-a", "--scope", "read,submit"],
    );
    assert!(created.status.success(), "{}", text(&created.stderr));
    let token = text(&created.stdout).trim().to_string();
    let id = token
        .strip_prefix("mdk_")
        .and_then(|rest| rest.split('_').next())
        .expect("a token mdk_<id>_<secret>")
        .to_string();
    assert_eq!(token.len(), 4 + 12 + 1 + 64, "{token}");

    let listed = text(&keys(&database, &["list"]).stdout);
    let line = listed
        .lines()
        .find(|l| l.starts_with(&id))
        .expect("the key is listed");
    let cells: Vec<&str> = line.split('\t').collect();
    assert_eq!(cells[..3], [id.as_str(), "lab-a", "submit,read"]);
    assert_eq!(cells[4], "-", "not revoked");
    assert!(
        !listed.contains(&token[17..]),
        "the secret is never shown again"
    );

    // The database holds the token's SHA-256 and nothing of the secret.
    let file = std::fs::read(dir.path().join("keys.db")).unwrap();
    let wal = std::fs::read(dir.path().join("keys.db-wal")).unwrap_or_default();
    let all = [file, wal].concat();
    let contains = |needle: &[u8]| all.windows(needle.len()).any(|w| w == needle);
    assert!(
        !contains(&token.as_bytes()[17..]),
        "the secret is not stored"
    );
    assert!(contains(
        hex::encode(Sha256::digest(token.as_bytes())).as_bytes()
    ));

    let revoked = keys(&database, &["revoke", &id]);
    assert!(revoked.status.success(), "{}", text(&revoked.stderr));
    let listed = text(&keys(&database, &["list"]).stdout);
    let line = listed.lines().find(|l| l.starts_with(&id)).unwrap();
    assert!(line.split('\t').nth(4).unwrap().ends_with('Z'), "{line}");
    let again = keys(&database, &["revoke", &id]);
    assert_eq!(again.status.code(), Some(2));
    assert!(
        text(&again.stderr).contains("id: no key"),
        "{}",
        text(&again.stderr)
    );

    // A key's own quotas are listed; `-` where the server's defaults apply.
    let own = keys(
        &database,
        &["create", "--tenant", "lab", "--rate", "2.5", "--queue", "7"],
    );
    assert!(own.status.success(), "{}", text(&own.stderr));
    let own_id = text(&own.stdout)[4..16].to_string();
    let listed = text(&keys(&database, &["list"]).stdout);
    let fields = |id: &str| -> Vec<String> {
        let line = listed.lines().find(|l| l.starts_with(id)).unwrap();
        line.split('\t').map(str::to_string).collect()
    };
    assert_eq!(fields(&own_id)[5..], ["2.5", "7"]);
    assert_eq!(fields(&id)[5..], ["-", "-"]);

    for (args, field) in [
        (
            &["create", "--tenant", "a b", "--scope", "read"][..],
            "tenant:",
        ),
        (&["create", "--tenant", "lab", "--scope", "write"], "scope:"),
        (
            &["create", "--tenant", "lab", "--rate", "0"],
            "--rate: must be",
        ),
        (
            &["create", "--tenant", "lab", "--rate", "NaN"],
            "--rate: must be",
        ),
        (
            &["create", "--tenant", "lab", "--queue", "0"],
            "--queue: must be",
        ),
    ] {
        let refused = keys(&database, args);
        assert_eq!(refused.status.code(), Some(2));
        assert!(
            text(&refused.stderr).contains(field),
            "{}",
            text(&refused.stderr)
        );
    }
}
