//! `scripts/fetch-fixtures`, the way an outsider gets the recordings the tests read: run
//! against a local mirror of the source repositories (this machine has no network), it fills a
//! folder of its own with every recording, each checked by its git blob hash, plus the
//! project's reference values; a file whose hash does not match is refused by name and never
//! written. Its list names every recording of the fixtures folder, and the reference values the
//! repository carries are those of the fixtures folder.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/fetch-fixtures")
}

/// (file, repo, commit, path) of every entry of the script's list.
fn entries() -> Vec<(String, String, String, String)> {
    let text = std::fs::read_to_string(script()).unwrap();
    let start = text.find("FIXTURES = [").unwrap();
    let end = start + text[start..].find("\n]\n").unwrap();
    let strings: Vec<String> = text[start..end]
        .split('"')
        .skip(1)
        .step_by(2)
        .map(String::from)
        .collect();
    assert_eq!(strings.len() % 5, 0, "five strings per entry");
    strings
        .chunks(5)
        .map(|c| (c[0].clone(), c[1].clone(), c[2].clone(), c[3].clone()))
        .collect()
}

fn fetch(base: &Path, dest: &Path) -> std::process::Output {
    Command::new("python3")
        .arg(script())
        .arg("--from")
        .arg(format!("file://{}", base.display()))
        .arg("--dest")
        .arg(dest)
        .output()
        .expect("python3 runs")
}

#[test]
fn the_script_fetches_every_recording_from_a_mirror_and_checks_each_hash() {
    let shared = common::fixtures_dir();
    let tmp = tempfile::tempdir().unwrap();
    let mirror = tmp.path().join("mirror");
    let list = entries();
    for (file, repo, commit, path) in &list {
        let at = mirror.join(repo).join("raw").join(commit).join(path);
        std::fs::create_dir_all(at.parent().unwrap()).unwrap();
        std::fs::copy(shared.join(file), &at).unwrap();
    }
    let dest = tmp.path().join("fixtures");
    let out = fetch(&mirror, &dest);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains(&format!("all {} recordings", list.len())),
        "{text}"
    );
    for entry in std::fs::read_dir(&shared).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        if name.ends_with(".md") {
            continue;
        }
        let (a, b) = (
            std::fs::read(shared.join(&name)).unwrap(),
            std::fs::read(dest.join(&name)),
        );
        assert_eq!(
            Some(a),
            b.ok(),
            "{name} differs from the fixtures folder's, or is missing"
        );
    }
    // A second run keeps what is there and checks it.
    let again = fetch(&mirror, &dest);
    assert!(again.status.success());
    assert!(String::from_utf8_lossy(&again.stdout).contains("(already there)"));

    // A corrupted file in the mirror is refused by name, and nothing is written for it.
    let (file, repo, commit, path) = &list[1];
    let at = mirror.join(repo).join("raw").join(commit).join(path);
    let mut bytes = std::fs::read(&at).unwrap();
    bytes[1000] ^= 1;
    std::fs::write(&at, bytes).unwrap();
    let fresh = tmp.path().join("fresh");
    let out = fetch(&mirror, &fresh);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains(&format!("error: {file}:")) && err.contains("not written"),
        "{err}"
    );
    assert!(!fresh.join(file).exists());
    assert!(!std::fs::read_dir(&fresh).unwrap().any(|e| e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .ends_with(".part")));
}

#[test]
fn the_repository_carries_the_fixtures_folders_reference_values() {
    let shared = common::fixtures_dir();
    let ours = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fixtures");
    for c3d in common::C3D_FIXTURES {
        let name = format!("{c3d}.ref.json");
        assert_eq!(
            std::fs::read(ours.join(&name)).ok(),
            std::fs::read(shared.join(&name)).ok(),
            "tests/data/fixtures/{name} differs from the fixtures folder's"
        );
    }
}
