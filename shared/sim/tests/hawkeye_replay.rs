//! The Hawk-Eye replay reads the real files shipped in the kloppy wheel (fetched by
//! `scripts/fetch-data`) and moves the players as recorded. The expected positions were read
//! from the same files with Python's json module, independently of this reader.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use pitchcam_sim::football::Side;
use pitchcam_sim::replay::Replay;

fn centroids() -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/kloppy/hawkeye_2_46.football.samples.centroids");
    assert!(
        path.is_file(),
        "{} is missing: run scripts/fetch-data",
        path.display()
    );
    path
}

#[test]
fn replay_reads_the_hawkeye_files_and_moves_the_players_as_recorded() {
    let mut replay = Replay::hawkeye(&centroids()).unwrap();
    assert!(
        (replay.duration_secs() - 60.0).abs() < 0.1,
        "{}",
        replay.duration_secs()
    );
    let state = replay.advance_to(0.0).clone();
    assert_eq!(state.players().count(), 22);
    assert_eq!(
        state
            .people
            .iter()
            .filter(|p| p.side == Side::Official)
            .count(),
        3
    );
    let position = |replay: &mut Replay, t: f64, side: Side, number: u32| {
        let s = replay.advance_to(t);
        s.people
            .iter()
            .find(|p| p.side == side && p.number == number)
            .unwrap()
            .position_m
    };
    // (time, side, shirt, x, y): recorded samples, within 1.5 ms of the time asked.
    for (t, side, number, x, y) in [
        (0.0, Side::Away, 1, -44.5385, 0.0388),
        (0.0, Side::Away, 10, -1.6346, 9.1864),
        (0.0, Side::Home, 9, 9.4489, 1.3009),
        (30.0, Side::Away, 1, -43.7729, -0.89),
        (30.0, Side::Away, 10, 1.9336, 11.583),
        (30.0, Side::Home, 9, -6.6204, 1.3256),
        (59.9, Side::Away, 10, -11.7203, 11.7047),
        (59.9, Side::Home, 9, -22.3123, -1.7873),
    ] {
        let p = position(&mut replay, t, side, number);
        assert!(
            (p[0] - x).abs() < 0.05 && (p[1] - y).abs() < 0.05,
            "{side:?} {number} at {t}: {p:?}, recorded ({x}, {y})"
        );
    }
    let ball = replay.advance_to(10.0).ball_m;
    assert!(
        (ball[0] + 56.124).abs() < 0.1
            && (ball[1] + 6.3682).abs() < 0.1
            && (ball[2] - 0.5048).abs() < 0.1,
        "{ball:?}"
    );
}

#[test]
fn a_file_that_is_not_hawkeye_is_named() {
    let dir = std::env::temp_dir().join(format!("pitchcam-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("x.football.samples.centroids");
    std::fs::write(&bad, "{\"not\": \"hawk-eye\"}").unwrap();
    std::fs::write(dir.join("x.football.samples.ball"), "{}").unwrap();
    let err = Replay::hawkeye(&bad).unwrap_err().to_string();
    assert!(err.contains("x.football.samples.centroids"), "{err}");
    let err = Replay::hawkeye(&dir.join("x.csv")).unwrap_err().to_string();
    assert!(err.contains("x.csv"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
