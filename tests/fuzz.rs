//! The bounded fuzzing run of CI: every input boundary for about a minute
//! in all, under a 2 GiB address space. A panic fails the test with the
//! case to run again; a hang or an abort ends the process, which fails it
//! too. The long run is `cargo run --release --example fuzz -- --minutes 30`.

use saccade::fuzz::{Campaign, TARGETS, limit_memory, run};
use std::time::Duration;

#[test]
fn a_minute_of_mutated_inputs_finds_no_panic_hang_or_abort() {
    limit_memory(2 << 30).unwrap();
    let campaign = Campaign {
        seed: 0x5ACC_ADE0,
        per_target: Duration::from_secs(8),
        only: Vec::new(),
        case: None,
        hang_after: Duration::from_secs(20),
        keep: Some(std::env::temp_dir().join("saccade-fuzz-failures")),
    };
    let tallies = run(&campaign, |t| {
        eprintln!(
            "fuzz {:<16} {:>9} cases {:>3} panics, slowest {:.1} ms",
            t.target,
            t.cases,
            t.panics,
            t.slowest.as_secs_f64() * 1e3
        )
    })
    .unwrap();
    assert_eq!(tallies.len(), TARGETS.len());
    for t in &tallies {
        assert!(t.cases >= 20, "{}: only {} cases ran", t.target, t.cases);
        assert_eq!(
            t.panics, 0,
            "{}: {} panics; the first: {:?} (run it again with `cargo run --release --example \
             fuzz -- --target {} --case N --seed {}`)",
            t.target, t.panics, t.first_panic, t.target, campaign.seed
        );
    }
    let cases: u64 = tallies.iter().map(|t| t.cases).sum();
    println!("fuzz: {cases} cases, 0 panics, 0 hangs, 0 aborts");
}
