//! Hostile input, many times over (nothing crashes on input): 10 000 mutated
//! scenario files, 10 000 live changes, 10 000 control messages and wire
//! samples, drawn from fixed seeds so that every run of the suite feeds the
//! same ones. Each must be taken or refused — never a panic or an abort —
//! and a refused scenario names its file and line.

use twinlayer_core::attacker::Link;
use twinlayer_core::live::{Change, LinkTamper, NewFollower};
use twinlayer_core::scenario::{self, Overrides};
use twinlayer_core::sim::Sim;
use twinlayer_wire::control::codec::{decode_command, encode_command};
use twinlayer_wire::control::{Command, Join, JoinPart};
use twinlayer_wire::msg::Header;

/// xorshift64*: a few lines, no dependency, the same draws everywhere.
struct Draw(u64);

/// The seed of a test's draws: its own, or `TWINLAYER_FUZZ_SEED` (to look
/// further than the suite does), mixed with the test's.
fn seed(own: u64) -> Draw {
    let extra = std::env::var("TWINLAYER_FUZZ_SEED").ok().and_then(|s| s.parse::<u64>().ok()).unwrap_or(0);
    Draw((own ^ extra.wrapping_mul(0x9e37_79b9_7f4a_7c15)).max(1))
}

impl Draw {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// Values that break things: extremes, wrong types, non-numbers.
const VALUES: &[&str] = &[
    "0",
    "-1",
    "1",
    "2",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-inf",
    "1e9",
    "1000000000",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551615",
    "-0.0",
    "0.5",
    "\"x\"",
    "[]",
    "{}",
    "[1, 2, 3]",
    "true",
    "[[2, 3, 4]]",
];

/// Model texts that once crashed, and others that could.
fn nasty_model(d: &mut Draw) -> String {
    let depth = 1 + d.below(80);
    match d.below(9) {
        0 => "-".repeat(d.below(20_000)) + "u",
        1 => format!("{}u{}", "sin(".repeat(depth), ")".repeat(depth)),
        2 => vec!["u"; 1 + d.below(9000)].join("+"),
        3 => (0..depth).fold("y".to_owned(), |a, i| format!("max(u, min(y + {i}, {a}))")),
        4 => (0..depth).fold("u".to_owned(), |a, _| format!("(u+1)*({a}+y)")),
        5 => format!("u^{}", d.pick(VALUES)),
        6 => "1/0 + u".to_owned(),
        7 => "sqrt(-1)*u + y".to_owned(),
        _ => (0..depth).fold("u".to_owned(), |a, _| format!("u^({a})")),
    }
}

/// One mutation of `text`.
fn mutate(text: &str, d: &mut Draw) -> String {
    let mut out: Vec<String> = text.lines().map(str::to_owned).collect();
    if out.is_empty() {
        return String::new();
    }
    let i = d.below(out.len());
    match d.below(10) {
        // A value replaced.
        0 | 1 => {
            if let Some((key, _)) = out[i].split_once('=') {
                out[i] = format!("{key}= {}", d.pick(VALUES));
            }
        }
        2 => {
            out.remove(i);
        }
        3 => {
            let line = out[i].clone();
            out.insert(i, line);
        }
        4 => {
            let j = d.below(out.len());
            out.swap(i, j);
        }
        5 => {
            let model = nasty_model(d);
            let key = *d.pick(&["plant", "twin", "signal", "y0", "value", "gain", "steps"]);
            if let Some(line) = out.iter_mut().find(|l| l.trim_start().starts_with(key)) {
                *line = format!("{key} = \"{model}\"");
            }
        }
        6 => {
            let cut = d.below(text.len());
            let cut = (0..=cut).rev().find(|&c| text.is_char_boundary(c)).unwrap_or(0);
            return text[..cut].to_owned();
        }
        // The attacks' steps moved to the first few, so that the sim below
        // runs them (those shipped start after step 200).
        8 => {
            let soon = 1 + d.below(4);
            for line in &mut out {
                let key = line.split('=').next().unwrap_or("").trim().to_owned();
                match key.as_str() {
                    "from" => *line = format!("from = {}", soon + 2),
                    "until" => *line = format!("until = {}", soon + 3 + d.below(10)),
                    "record" => *line = format!("record = [1, {}]", 1 + d.below(3)),
                    _ => {}
                }
            }
        }
        // An attack's own field given a hostile value.
        9 => {
            let key = *d.pick(&[
                "links",
                "record",
                "p",
                "loop",
                "steps",
                "value",
                "gain",
                "from",
                "until",
                "followers",
                "cut",
                "through_adversary",
                "sigma",
                "chi2",
                "cusum",
            ]);
            let value = *d.pick(
                &[
                    VALUES,
                    &["[\"0->1\", \"0->1\"]", "[\"9->1\"]", "[\"1->0\"]", "[5, 1]", "[0, 0]", "\"1e9\""],
                    &["[0]", "[99]", "[-1]", "[]", "[1, 1, 3]", "true", "false"],
                    &[
                        "{ window = 0, threshold = 1 }",
                        "{ window = 100000, threshold = 1 }",
                        "{ drift = -1, threshold = 1e308 }",
                    ],
                ]
                .concat(),
            );
            match out.iter_mut().filter(|l| l.trim_start().starts_with(key)).nth(d.below(3)) {
                Some(line) => *line = format!("{key} = {value}"),
                None => out.insert(i, format!("{key} = {value}")),
            }
        }
        _ => {
            let key = *d.pick(&["steps", "seed", "transient", "[topology]\nn", "bogus"]);
            out.insert(i, format!("{key} = {}", d.pick(VALUES)));
        }
    }
    out.join("\n")
}

/// Guards scenario loading and the first steps of what loads: 10 000
/// mutated scenario files, none of which panics or aborts, each refusal
/// naming the file and a line.
#[test]
fn ten_thousand_mutated_scenarios() {
    let mut d = seed(0x5eed_1234_5678_9abc);
    let bases: Vec<&str> = scenario::EMBEDDED.iter().map(|e| e.text).collect();
    let (mut taken, mut refused) = (0, 0);
    for case in 0..10_000 {
        let mut text = (*d.pick(&bases)).to_owned();
        for _ in 0..1 + d.below(3) {
            text = mutate(&text, &mut d);
        }
        match scenario::load("fuzz.toml", &text, &Overrides::default()) {
            Ok(s) => {
                taken += 1;
                if let Ok(mut sim) = Sim::new(&s) {
                    for _ in 0..s.steps.min(20) {
                        if sim.step().is_err() {
                            break;
                        }
                    }
                }
            }
            Err(e) => {
                refused += 1;
                let msg = e.to_string();
                let located =
                    msg.split("fuzz.toml:").skip(1).any(|rest| rest.starts_with(|c: char| c.is_ascii_digit()));
                assert!(located, "case {case}: the refusal names no line:\n{msg}\n--- input:\n{text}");
            }
        }
    }
    eprintln!("{taken} mutated scenarios taken, {refused} refused");
    assert!(taken > 100 && refused > 1000, "the mutations should both pass and fail: {taken} taken, {refused} refused");
}

/// Guards live changes: 10 000 drawn changes (attacks on links and on
/// readings, joiners with extreme values and models, drops, at any step)
/// applied to the paper's scenario (readings through the adversary or not),
/// each accepted or refused, never a panic.
#[test]
fn ten_thousand_drawn_live_changes() {
    let mut d = seed(0x0dd_c0ffee);
    let e = scenario::embedded("paper").unwrap();
    let direct = scenario::load(e.name, e.text, &Overrides::default()).unwrap();
    let set = vec![("attack.through_adversary".to_owned(), "true".to_owned())];
    let routed = scenario::load(e.name, e.text, &Overrides { set, ..Overrides::default() }).unwrap();
    let number = |d: &mut Draw| -> f64 { d.pick(VALUES).parse().unwrap_or_else(|_| d.below(100) as f64) };
    let (mut taken, mut refused) = (0, 0);
    for _ in 0..10_000 {
        let id = *d.pick(&[0u32, 1, 2, 4, 5, 7, u32::MAX]);
        let links = |d: &mut Draw| -> Vec<Link> {
            (0..d.below(4)).map(|_| Link { from: d.below(6) as u32, to: d.below(6) as u32 }).collect()
        };
        let steps = [None, Some(0), Some(1), Some(u64::MAX)][d.below(4)];
        let s = if d.below(4) == 0 { &direct } else { &routed };
        let change = match d.below(10) {
            8 => {
                use twinlayer_core::live::ReadingTamper;
                let attack = match d.below(3) {
                    0 => ReadingTamper::Sensor { value: nasty_model(&mut d).replace('u', "t") },
                    1 => ReadingTamper::Reference { value: nasty_model(&mut d).replace(['u', 'y'], "v") },
                    _ => ReadingTamper::Cut,
                };
                let followers = (0..d.below(4)).map(|_| *d.pick(&[0u32, 1, 3, 4, 9, u32::MAX])).collect();
                Change::Reading { attack, followers, steps }
            }
            9 => {
                let kind = (d.below(2) == 0).then(|| d.pick(&["sensor", "reference", "fdi", ""]).to_string());
                let followers = (d.below(2) == 0).then(|| (0..d.below(3)).map(|_| d.below(6) as u32).collect());
                Change::ReadingStop { kind, followers }
            }
            0 => {
                let links = (d.below(2) == 0).then(|| links(&mut d));
                Change::DosStart { links, steps }
            }
            6 => {
                let attack = match d.below(4) {
                    0 => LinkTamper::Fdi { value: nasty_model(&mut d).replace(['u', 'y'], "v") },
                    1 => LinkTamper::Replay {
                        record: [*d.pick(&[0, 1, 5, 400, u64::MAX]), *d.pick(&[0, 2, 300, 2000, u64::MAX])],
                        looped: d.below(2) == 0,
                    },
                    2 => LinkTamper::Delay {
                        steps: d.pick(&[VALUES, &["t", "k", "1000", "1001", "t/2"]].concat()).to_string(),
                    },
                    _ => LinkTamper::Loss { p: number(&mut d) },
                };
                Change::Attack { attack, links: links(&mut d), steps }
            }
            7 => {
                let kind =
                    (d.below(2) == 0).then(|| d.pick(&["fdi", "replay", "delay", "loss", "dos", ""]).to_string());
                let links = (d.below(2) == 0).then(|| links(&mut d));
                Change::AttackStop { kind, links }
            }
            1 => Change::DosStop,
            2 => Change::AaSet { follower: id, signal: nasty_model(&mut d).replace(['u', 'y'], "k"), gain: None },
            3 => Change::AaClear { follower: id },
            4 => {
                let twin = (d.below(2) == 0).then(|| nasty_model(&mut d));
                Change::AddFollower(NewFollower {
                    id,
                    plant: nasty_model(&mut d),
                    twin,
                    hears: (0..d.below(3)).map(|_| d.below(8) as u32).collect(),
                    pinned: d.below(2) == 0,
                    y0: number(&mut d),
                    twin_y0: number(&mut d),
                })
            }
            _ => Change::DropFollower { follower: id },
        };
        let k0 = *d.pick(&[0, 1, 2, 500, 1000, 1001, u64::MAX]);
        match change.apply(s, k0) {
            Ok(applied) => {
                taken += 1;
                let _ = applied.scenario.resolved_toml();
                // What an attack on links makes of the run, from its first step.
                if matches!(change, Change::Attack { .. } | Change::Reading { .. })
                    && let Ok(mut sim) = Sim::new(&applied.scenario)
                {
                    for _ in 0..30 {
                        if sim.step().is_err() {
                            break;
                        }
                    }
                }
            }
            Err(_) => refused += 1,
        }
    }
    eprintln!("{taken} drawn changes taken, {refused} refused");
    assert!(taken > 100 && refused > 1000, "{taken} taken, {refused} refused");
}

/// Guards the control plane's decoder and the wire's: 10 000 byte strings
/// (random, and valid commands cut short or with bytes changed) each decode
/// to a command or an error; the same for Zenoh samples and headers.
#[test]
fn ten_thousand_control_messages_and_samples() {
    let mut d = seed(0x0bad_b17e5);
    let valid: Vec<Vec<u8>> = [
        Command::Status,
        Command::Step { steps: u64::MAX },
        Command::Change(Change::AaSet { follower: 1, signal: "0.1*k".into(), gain: None }),
        Command::Join(Join {
            member: "twin-5".into(),
            pid: 1,
            part: JoinPart::Twin { model: "u".into(), hears: vec![4], pinned: false, y0: 0.0 },
        }),
    ]
    .iter()
    .map(encode_command)
    .collect();
    for _ in 0..10_000 {
        let mut bytes: Vec<u8> =
            if d.below(2) == 0 { (0..d.below(64)).map(|_| d.next() as u8).collect() } else { d.pick(&valid).clone() };
        if !bytes.is_empty() {
            for _ in 0..d.below(4) {
                let i = d.below(bytes.len());
                bytes[i] = d.next() as u8;
            }
            let keep = d.below(bytes.len() + 1);
            bytes.truncate(keep);
        }
        let _ = decode_command(&bytes);
        let _ = twinlayer_wire::bytes::decode(&bytes);
        let h = Header {
            kind: d.next() as u32 % 40,
            role: d.next() as u32 % 8,
            id: d.next() as u32,
            incarnation: d.next() as u32,
            k: d.next(),
            epoch: d.next(),
        };
        let _ = h.message(&[f64::from_bits(d.next())]);
    }
}
