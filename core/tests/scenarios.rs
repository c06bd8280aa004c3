//! Scenario validation: every bad-input class of DESIGN.md §5 gets a message
//! naming the file, line, field and what is wrong; valid files resolve into a
//! form that reproduces them.

use twinlayer_core::scenario::{self, Overrides, Scenario, ScenarioError};
use twinlayer_core::sim;

const BASE: &str = r#"name = "small"
steps = 50
seed = 3

[leader]
output = "sin(pi*k/100)"

[topology]
hears = { 1 = [2], 2 = [1] }
pinned = [1]

[twin_control]
eta = 1.0
mu = 1.0
gamma = 0.5
lambda = 1.0

[agent_control]
eta = 0.9
mu = 1.0
gamma = 0.8
lambda = 1.0
d_bar = 0.03

[[follower]]
id = 1
plant = "abs(y)*u/(1+abs(y)^2) + 0.5*u"
twin = "abs(y)*u/(1+abs(y)^2) + u"

[[follower]]
id = 2
plant = "abs(y)*u/(1+abs(y)^2) + 0.5*u"
twin = "abs(y)*u/(1+abs(y)^2) + u"

[attack.dos]
intervals = [[10, 15]]
energy = { M = 10, beta = 0.2 }
"#;

fn load(text: &str) -> Result<Scenario, ScenarioError> {
    scenario::load("small.toml", text, &Overrides::default())
}

/// The error message for `text`, which must be invalid.
fn error(text: &str) -> String {
    match load(text) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

fn edit(from: &str, to: &str) -> String {
    assert!(BASE.contains(from), "{from}");
    BASE.replacen(from, to, 1)
}

fn assert_has(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "message lacks {p:?}:\n{msg}");
    }
}

/// Guards that the base file used below is valid, so each test's failure is its own edit's.
#[test]
fn base_is_valid() {
    let s = load(BASE).unwrap();
    assert_eq!(s.len(), 2);
    assert_eq!(s.followers[0].twin_y0, 0.0, "twin_y0 defaults to y0");
}

/// Guards TOML syntax errors: file, line and column.
#[test]
fn syntax_error() {
    let msg = error(&edit("steps = 50", "steps = = 50"));
    assert_has(&msg, &["small.toml:2:"]);
}

/// Guards unknown fields, at the top and nested, with the known ones listed.
#[test]
fn unknown_fields() {
    let msg = error(&edit("seed = 3", "seed = 3\nsteps_max = 9"));
    assert_has(&msg, &["small.toml:4:1", "unknown field `steps_max`", "expected one of"]);
    let msg = error(&edit("gamma = 0.5", "gamma = 0.5\ngama = 0.5"));
    assert_has(&msg, &["small.toml:16:1", "unknown field `gama`"]);
}

/// Guards every unknown field at once (finding: of two `mue` typos in one
/// file only the second was reported): each with its line and a
/// suggestion, in the file's order, then the file's other problems — a
/// typo of a required field (`mue` for `mu`) does not hide the rest.
#[test]
fn every_unknown_field_at_once() {
    let text = edit("mu = 1.0", "mue = 1.0");
    let text = text.replacen("mu = 1.0", "mue = 1.0", 1);
    let text = text.replacen("seed = 3", "seed = 3\nsteps_max = 9", 1).replacen("gamma = 0.8", "gamma = -0.8", 1);
    let msg = error(&text);
    let lines: Vec<String> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| l.starts_with("mue"))
        .map(|(i, _)| format!("small.toml:{}:1: unknown field `mue`", i + 1))
        .collect();
    assert_eq!(lines.len(), 2);
    assert_has(&msg, &["has 4 problems", "small.toml:4:1: unknown field `steps_max`", &lines[0], &lines[1]]);
    assert_has(&msg, &["did you mean `mu`", "agent_control.gamma: must be positive, not -0.8"]);
    let at = |s: &str| msg.find(s).unwrap();
    assert!(at("steps_max") < at(&lines[0]) && at(&lines[0]) < at(&lines[1]), "{msg}");
    assert!(at(&lines[1]) < at("must be positive"), "unknown fields first: {msg}");
}

/// Guards a missing required field.
#[test]
fn missing_field() {
    let msg = error(&edit("steps = 50\n", ""));
    assert_has(&msg, &["missing field `steps`"]);
}

/// Guards duplicate followers.
#[test]
fn duplicate_follower() {
    let msg = error(&BASE.replace("id = 2", "id = 1"));
    assert_has(&msg, &["follower[1].id", "follower 1 is defined twice", "small.toml:31:6"]);
}

/// Guards references to followers that are not defined, in each place ids appear.
#[test]
fn unknown_ids() {
    let msg = error(&edit("2 = [1] }", "2 = [1, 7] }"));
    assert_has(&msg, &["small.toml:9:", "topology.hears.2[1]", "follower 7 is not defined (followers: 1, 2)"]);
    let msg = error(&edit("pinned = [1]", "pinned = [1, 5]"));
    assert_has(&msg, &["topology.pinned[1]", "follower 5 is not defined"]);
    let msg = error(&format!("{BASE}\n[[attack.actuation]]\nfollower = 9\nsignal = \"0.01*k\"\n"));
    assert_has(&msg, &["attack.actuation[0].follower", "follower 9 is not defined"]);
    let msg = error(&edit("pinned = [1]", "pinned = [0]"));
    assert_has(&msg, &["from 1 on (0 is the leader)"]);
    let msg = error(&edit("2 = [1] }", "2 = [2] }"));
    assert_has(&msg, &["follower 2 cannot hear itself"]);
}

/// Guards a follower defined without a plant, and the hint about defaults.
#[test]
fn follower_without_model() {
    let msg = error(&BASE.replacen("plant = \"abs(y)*u/(1+abs(y)^2) + 0.5*u\"\n", "", 1));
    assert_has(&msg, &["follower 1 has no plant", "[follower_defaults]", "small.toml:25:1: follower[0]"]);
}

/// Guards Assumption 1: a follower that no path from the leader reaches.
#[test]
fn no_path_from_the_leader() {
    let msg = error(&edit("hears = { 1 = [2], 2 = [1] }", "hears = { 1 = [], 2 = [] }"));
    assert_has(&msg, &["follower 2 has no path from the leader (Assumption 1)", "small.toml:8:"]);
}

/// Guards expressions that do not parse or use unknown variables, with the column.
#[test]
fn bad_expressions() {
    let msg = error(&edit("output = \"sin(pi*k/100)\"", "output = \"sin(pi*y/100)\""));
    assert_has(&msg, &["leader.output", "unknown variable `y` at column 8", "may use only `k`", "small.toml:6:"]);
    let msg = error(&BASE.replacen("+ 0.5*u\"", "+ 0.5*\"", 1));
    assert_has(&msg, &["follower[0].plant", "expected a number, a name or `(`", "found the end"]);
    let msg = error(&BASE.replacen("+ u\"", "+ cosh(u)\"", 1));
    assert_has(&msg, &["follower[0].twin", "unknown function `cosh`"]);
}

/// Guards DoS intervals: the energy bound, the first step DoS can act, order.
#[test]
fn bad_dos() {
    let msg = error(&edit("intervals = [[10, 15]]", "intervals = [[10, 30]]"));
    assert_has(
        &msg,
        &[
            "attack.dos.intervals[0]",
            "breaks the energy bound of Assumption 5",
            "15 attacked steps in 0..=24 but M + βk = 10 + 0.2·24 = 14.8",
        ],
    );
    let msg = error(&edit("intervals = [[10, 15]]", "intervals = [[1, 5]]"));
    assert_has(&msg, &["DoS acts from k = 2 on"]);
    let msg = error(&edit("intervals = [[10, 15]]", "intervals = [[10, 15], [12, 14]]"));
    assert_has(&msg, &["attack.dos.intervals[1]", "overlaps"]);
    let msg = error(&edit("intervals = [[10, 15]]", "intervals = [[10, 10]]"));
    assert_has(&msg, &["is empty"]);
    let msg = error(&edit("energy = { M = 10, beta = 0.2 }", "energy = { M = 10, beta = 1.5 }"));
    assert_has(&msg, &["attack.dos.energy.beta", "β must be in (0, 1)"]);
    let msg = error(&edit("intervals = [[10, 15]]", "random = { p_start = 0.1, length = [3, 2] }"));
    assert_has(&msg, &["attack.dos.random.length", "not a length range"]);
}

/// Guards non-positive penalties and out-of-range gains, all reported at once.
#[test]
fn bad_gains_all_at_once() {
    let text = edit("mu = 1.0\ngamma = 0.5\nlambda = 1.0", "mu = 0.0\ngamma = -0.5\nlambda = -1.0").replacen(
        "eta = 0.9",
        "eta = 2.5",
        1,
    );
    let msg = error(&text);
    assert_has(
        &msg,
        &[
            "has 4 problems",
            "small.toml:14:6: twin_control.mu: must be positive, not 0",
            "twin_control.gamma: must be positive, not -0.5",
            "twin_control.lambda: must be positive, not -1",
            "agent_control.eta: the estimator step η must be in (0, 2), not 2.5",
        ],
    );
    let msg = error(&edit("d_bar = 0.03\n", ""));
    assert_has(&msg, &["the compensator needs `d_bar`"]);
}

/// Guards the leader's and the topology's either-or fields.
#[test]
fn either_or_sections() {
    let msg = error(&edit("output = \"sin(pi*k/100)\"", "output = \"k\"\nnext = \"y0\""));
    assert_has(&msg, &["give either `output`", "not both"]);
    let msg = error(&edit("output = \"sin(pi*k/100)\"", "next = \"0.9*y0\""));
    assert_has(&msg, &["needs `y0_init`"]);
    let msg = error(&edit("pinned = [1]", "pinned = [1]\nkind = \"ring\"\nn = 2"));
    assert_has(&msg, &["either `hears` lists or a generated `kind`"]);
    let msg = error(&edit("hears = { 1 = [2], 2 = [1] }", "kind = \"torus\"\nn = 2"));
    assert_has(&msg, &["`torus` is not a topology kind"]);
}

/// Guards generated topologies with shared defaults and per-follower overrides.
#[test]
fn generated_topology_with_defaults() {
    let e = scenario::embedded("ring64").unwrap();
    let s = scenario::load(e.name, e.text, &Overrides::default()).unwrap();
    assert_eq!(s.len(), 64);
    assert_eq!(s.topology.hears(0), &[1, 63]);
    assert_eq!(s.followers[19].plant.source(), "abs(y)*u/(1+abs(y)^3) + 0.9*u", "follower 20's own plant");
    assert_eq!(s.followers[19].twin.as_ref().unwrap().source(), "abs(y)*u/(1+abs(y)^2) + u", "default twin");
    assert_eq!(s.topology.max_in_degree(), 3);
}

/// Guards the resolved scenario: re-loading it gives the same trajectory bit for
/// bit, for every embedded scenario (including a generated topology and random DoS).
#[test]
fn resolved_scenarios_reproduce() {
    for e in scenario::EMBEDDED {
        let s = scenario::load(e.name, e.text, &Overrides::default()).unwrap();
        let again = scenario::load("resolved", &s.resolved_toml(), &Overrides::default()).unwrap();
        assert_eq!(again.attack.dos, s.attack.dos, "{}", e.name);
        let (a, b) = (sim::simulate(&s), sim::simulate(&again));
        assert_eq!(twinlayer_core::record::csv(&a.rows), twinlayer_core::record::csv(&b.rows), "{}", e.name);
    }
}

/// Guards random DoS: drawn from the seed, the same seed gives the same
/// schedule, another seed another, and the resolved file holds the intervals.
#[test]
fn random_dos_follows_the_seed() {
    let e = scenario::embedded("paper-random-dos").unwrap();
    let with_seed =
        |seed| scenario::load(e.name, e.text, &Overrides { seed: Some(seed), ..Overrides::default() }).unwrap();
    let (a, b, c) = (with_seed(1), with_seed(1), with_seed(2));
    assert_eq!(a.attack.dos, b.attack.dos);
    assert_ne!(a.attack.dos, c.attack.dos);
    assert!(!a.attack.dos.intervals().is_empty());
    assert!(a.resolved_toml().contains("intervals = [["), "{}", a.resolved_toml());
    assert!(!a.resolved_toml().contains("\nrandom ="), "the draw is written out, not redone");
    assert!(a.resolved_toml().contains("# attack.dos.intervals were drawn from seed 1"));
}

/// Guards `--set`: a TOML value at a dotted path, and a clear error when the path is not a table.
#[test]
fn set_overrides() {
    let set = |k: &str, v: &str| Overrides { set: vec![(k.into(), v.into())], ..Overrides::default() };
    let s = scenario::load("small.toml", BASE, &set("twin_control.gamma", "0.3")).unwrap();
    assert_eq!(s.twin_gains.gamma, 0.3);
    let err = scenario::load("small.toml", BASE, &set("steps.x", "3")).unwrap_err().to_string();
    assert!(err.contains("`steps` is not a table"), "{err}");
    // A type error names the field and the override (finding: "invalid type: string", no field).
    let err = scenario::load("small.toml", BASE, &set("twin_control.gamma", "\"fast\"")).unwrap_err().to_string();
    assert!(
        err.contains("small.toml: twin_control.gamma: invalid type: string \"fast\", expected f64 (as set by `--set twin_control.gamma=\"fast\"`)"),
        "{err}"
    );
    // List elements, by index and by a field's value.
    let s = scenario::load("small.toml", BASE, &set("follower[1].y0", "0.5")).unwrap();
    assert_eq!(s.followers[1].y0, 0.5);
    let s = scenario::load("small.toml", BASE, &set("follower[id=1].twin_y0", "-0.25")).unwrap();
    assert_eq!(s.followers[0].twin_y0, -0.25);
    let err = scenario::load("small.toml", BASE, &set("follower[id=1].plant", "u*q")).unwrap_err().to_string();
    assert!(
        err.contains("follower[0].plant: in `u*q`") && err.contains("(as set by `--set follower[id=1].plant=u*q`)"),
        "{err}"
    );
    let err = scenario::load("small.toml", BASE, &set("follower[9].y0", "1")).unwrap_err().to_string();
    assert!(err.contains("follower[9].y0: `follower` has"), "{err}");
    // A value the option set is refused as the option's, not at the file's line.
    let err = scenario::load("small.toml", BASE, &set("steps", "0")).unwrap_err();
    assert_eq!(err.issues[0].location, None, "{err}");
    assert!(err.to_string().contains("steps: must be from 1 to 10000000, not 0 (as set by `--set steps=0`)"), "{err}");
    let err = scenario::load("small.toml", BASE, &set("twin_control", "{ eta = 3, mu = 1, gamma = 1, lambda = 1 }"))
        .unwrap_err();
    assert!(err.to_string().contains("(as set by `--set twin_control="), "{err}");
    // One the option did not set keeps its line.
    let bad = BASE.replace("steps = ", "steps = 0 #");
    let err = scenario::load("small.toml", &bad, &set("seed", "3")).unwrap_err();
    assert!(err.issues[0].location.is_some() && !err.to_string().contains("as set by"), "{err}");
}

/// Guards per-link DoS and segmented actuation attacks in files: links that
/// are not in the topology, malformed links, overlapping segments and a
/// union of attacks that breaks the energy bound are each named.
#[test]
fn bad_targeted_dos_and_segments() {
    let targeted = |links: &str, intervals: &str| {
        format!("{BASE}\n[[attack.dos.targeted]]\nlinks = {links}\nintervals = {intervals}\n")
    };
    assert!(load(&targeted(r#"["0->1", "2->1"]"#, "[[20, 24]]")).is_ok());
    let msg = error(&targeted(r#"["0->2", "1-2"]"#, "[[20, 24]]"));
    assert_has(
        &msg,
        &[
            "attack.dos.targeted[0].links[0]: link 0->2 is not in the topology: follower 2 does not hear the leader",
            "attack.dos.targeted[0].links[1]: `1-2` is not a link",
        ],
    );
    let msg = error(&targeted(r#"["1->2"]"#, "[[16, 30]]"));
    assert_has(&msg, &["attack.dos:", "together breaks the energy bound of Assumption 5"]);
    let attack =
        |segments: &str| format!("{BASE}\n[[attack.actuation]]\nfollower = 1\nsignal = \"0.01*k\"\n{segments}");
    let msg = error(&attack("\n[[attack.actuation]]\nfollower = 1\nsignal = \"t\"\nfrom = 20\n"));
    assert_has(&msg, &["attack.actuation[1].from", "overlaps its attack from k = 0"]);
    let ok = attack("until = 20\n\n[[attack.actuation]]\nfollower = 1\nsignal = \"0.2 - 0.01*t\"\nfrom = 20\n");
    let s = load(&ok).unwrap();
    assert_eq!((s.attack.chi(0, 19), s.attack.chi(0, 20), s.attack.chi(0, 25)), (0.01 * 19.0, 0.2, 0.2 - 0.05));
}

/// Guards the attacks on links in files (DESIGN.md §10): each bad field is
/// named with its line and what is wrong — links not in the topology, a
/// window that ends before it starts, a recording not over before its
/// replay or shorter than a replay played once, a delay that is not a whole
/// number in range at some step, a probability outside [0, 1], two attacks
/// of one class on one link at once, a tape too big for the adversary's state.
#[test]
fn bad_attacks_on_links() {
    let with = |tables: &str| format!("{BASE}\n{tables}");
    let ok = with(
        "[[attack.fdi]]\nlinks = [\"0->1\"]\nvalue = \"v + 0.1\"\nfrom = 5\nuntil = 9\n\n[[attack.delay]]\nlinks = [\"2->1\"]\nsteps = \"1 + step(k - 20)\"\n\n[[attack.replay]]\nlinks = [\"0->1\"]\nrecord = [1, 10]\nloop = true\nfrom = 20\n\n[[attack.loss]]\nlinks = [\"1->2\"]\np = 0.5\n",
    );
    let s = load(&ok).unwrap();
    assert_eq!(s.attack.links.attacks().len(), 4);
    assert_eq!(s.attack.links.tape_len(), 3 + 9, "a delay of at most 2 keeps 3 values, the replay 9");
    let msg = error(&with("[[attack.fdi]]\nlinks = [\"0->2\", \"1->9\"]\nvalue = \"v + w\"\nfrom = 0\n"));
    assert_has(
        &msg,
        &[
            "attack.fdi[0].links[0]: link 0->2 is not in the topology: follower 2 does not hear the leader",
            "attack.fdi[0].links[1]: link 1->9 is not in the topology",
            "attack.fdi[0].value: in `v + w`: unknown variable `w`",
            "attack.fdi[0].from: attacks on links act from step 1 on",
        ],
    );
    let msg = error(&with("[[attack.replay]]\nlinks = [\"0->1\"]\nrecord = [10, 30]\nfrom = 20\n"));
    assert_has(&msg, &["attack.replay[0].record: the recording [10, 30) must be over before the replay starts at 20"]);
    let msg = error(&with("[[attack.replay]]\nlinks = [\"0->1\"]\nrecord = [1, 5]\nfrom = 20\nuntil = 30\n"));
    assert_has(
        &msg,
        &["attack.replay[0].until: a replay played once lasts as long as its recording, 4 steps: until ≤ 24"],
    );
    let msg = error(&with("[[attack.delay]]\nlinks = [\"2->1\"]\nsteps = \"t/2\"\nfrom = 3\n"));
    assert_has(
        &msg,
        &["attack.delay[0].steps: a delay is a whole number of steps from 0 to 1000, but it is 0.5 at k = 4"],
    );
    let msg = error(&with("[[attack.delay]]\nlinks = [\"2->1\"]\nsteps = -1\n"));
    assert_has(
        &msg,
        &["attack.delay[0].steps: a delay is a whole number of steps from 0 to 1000, but it is -1 at k = 1"],
    );
    let msg = error(&with("[[attack.loss]]\nlinks = [\"1->2\"]\np = 1.5\nuntil = 1\n"));
    assert_has(
        &msg,
        &[
            "attack.loss[0].p: a probability is in [0, 1], not 1.5",
            "attack.loss[0].until: must be after `from` = 1, not 1",
        ],
    );
    let two = "[[attack.delay]]\nlinks = [\"2->1\", \"0->1\"]\nsteps = 1\nuntil = 30\n\n[[attack.replay]]\nlinks = [\"0->1\"]\nrecord = [1, 10]\nfrom = 25\n";
    let msg = error(&with(two));
    assert_has(
        &msg,
        &["attack.delay[0]: link 0->1 has two delays or replays at step 25: this one and [[attack.replay]] entry 0"],
    );
    let big =
        "[[attack.replay]]\nlinks = [\"0->1\", \"2->1\", \"1->2\"]\nrecord = [1, 2000]\nloop = true\nfrom = 2000\n";
    let msg = error(&format!("{}\n{big}", BASE.replace("steps = 50", "steps = 3000")));
    assert_has(&msg, &["attack: the delays and replays keep 5997 values of the links they attack, more than the 4096"]);
}

/// Guards `[[attack.sensor]]` and `[[attack.reference]]`: followers,
/// expressions, steps, a reference both false and cut or neither, two of a
/// kind on one follower at once, and readings kept from the adversary while
/// attacked — each refused with its field; a valid pair routes readings
/// through the adversary.
#[test]
fn bad_attacks_on_readings() {
    let with = |tables: &str| format!("{BASE}\n{tables}");
    let ok = with(
        "[[attack.sensor]]\nfollowers = [1]\nvalue = \"y + 0.1*t\"\nfrom = 5\nuntil = 9\n\n[[attack.reference]]\nfollowers = [2]\ncut = true\nfrom = 3\n",
    );
    let s = load(&ok).unwrap();
    assert_eq!(s.attack.cpl.attacks.len(), 2);
    assert!(s.attack.cpl.through_adversary, "attacked readings pass through the adversary");
    assert!(load(&s.resolved_toml()).unwrap().attack.cpl.through_adversary);
    assert!(!load(BASE).unwrap().attack.cpl.through_adversary, "and only then");
    let msg = error(&with("[[attack.sensor]]\nfollowers = [0, 7]\nvalue = \"y + v\"\nfrom = 0\nuntil = 0\n"));
    assert_has(
        &msg,
        &[
            "attack.sensor[0].followers[0]: follower ids are whole numbers from 1 on",
            "attack.sensor[0].followers[1]: follower 7 is not defined",
            "attack.sensor[0].value: in `y + v`: unknown variable `v`",
            "attack.sensor[0].from: attacks on readings act from step 1 on, not 0",
        ],
    );
    let msg = error(&with(
        "[[attack.reference]]\nfollowers = [1]\nvalue = \"v\"\ncut = true\n\n[[attack.reference]]\nfollowers = []\n",
    ));
    assert_has(
        &msg,
        &[
            "attack.reference[0]: give `value` (false data) or `cut = true` (nothing arrives), not both",
            "attack.reference[1].followers: name at least one follower",
            "attack.reference[1]: give `value` = a(k, t, v) (false data) or `cut = true`",
        ],
    );
    let two = "[[attack.sensor]]\nfollowers = [1, 2]\nvalue = \"y\"\nfrom = 2\nuntil = 10\n\n[[attack.sensor]]\nfollowers = [2]\nvalue = \"2*y\"\nfrom = 8\n";
    assert_has(&error(&with(two)), &["attack.sensor[1]: follower 2 has two sensor attacks at step 8"]);
    // Without twins there is no reference: its attacks are checked and do nothing.
    let single = BASE.replacen("seed = 3", "seed = 3\ntwin_layer = false", 1);
    let s = load(&format!("{single}\n[[attack.reference]]\nfollowers = [1]\ncut = true\n")).unwrap();
    assert!(s.attack.cpl.attacks.is_empty() && !s.attack.cpl.through_adversary);
    assert!(
        error(&format!("{single}\n[[attack.reference]]\nfollowers = [8]\ncut = true\n"))
            .contains("follower 8 is not defined")
    );
    let kept = "[attack]\nthrough_adversary = false\n\n[[attack.sensor]]\nfollowers = [1]\nvalue = \"y\"\n";
    assert_has(
        &error(&with(kept)),
        &["attack.through_adversary: the attacks on sensors and references act in the adversary"],
    );
}

/// Guards `[detect]`'s validation: σ, windows, thresholds, drift and steps
/// each refused with its field; a detector testing nothing refused with the
/// reason; without the twin layer, the agents watch their links.
#[test]
fn bad_detectors() {
    let with = |tables: &str| format!("{BASE}\n{tables}");
    let ok = with(
        "[detect.links]\nsigma = 0.01\nchi2 = { window = 4, threshold = 20 }\n\n[detect.residual]\nsigma = 0.1\ncusum = { drift = 1, threshold = 5 }\nfrom = 7\n",
    );
    let s = load(&ok).unwrap();
    assert_eq!(s.detect.links.map(|t| t.from), Some(200), "from defaults to the transient");
    assert_eq!(s.detect.residual.map(|t| t.from), Some(7));
    let again = load(&s.resolved_toml()).unwrap();
    assert_eq!(again.detect, s.detect, "the resolved scenario keeps the detectors");
    let msg = error(&with(
        "[detect.links]\nsigma = -1\nchi2 = { window = 0, threshold = nan }\ncusum = { drift = -2, threshold = 0 }\nfrom = -3\n",
    ));
    assert_has(
        &msg,
        &[
            "detect.links.sigma: must be positive, not -1",
            "detect.links.chi2: window must be a whole number of residuals from 1 to 100, not 0",
            "detect.links.chi2: must be positive, not NaN",
            "detect.links.cusum: drift must be zero or positive, not -2",
            "detect.links.cusum: must be positive, not 0",
            "detect.links.from: steps are whole numbers from 0 on, not -3",
        ],
    );
    let msg = error(&with("[detect.residual]\nsigma = 1\n"));
    assert_has(&msg, &["detect.residual: give chi2 = { window, threshold }, cusum = { drift, threshold } or both"]);
    // The ablation without twins keeps its detectors: the residual watches nothing, links the agents' links.
    let single = BASE.replacen("seed = 3", "seed = 3\ntwin_layer = false", 1);
    let s = load(&format!("{single}\n{}", ok.trim_start_matches(BASE))).unwrap();
    assert_eq!((s.tests().0, s.tests().1), (None, s.detect.links));
    let msg = error(&with("[detect.links]\nsigma = 1\nchi2 = { window = 101, threshold = 1 }\nspeed = 3\n"));
    assert_has(&msg, &["speed"]);
}

/// Guards the limits on work and memory (each refused with its field and the
/// limit, where they were once accepted and never finished or took
/// gigabytes): steps, followers, links, rows of the record; and random DoS
/// windows drawn only within the run, however far `to` reaches.
#[test]
fn limits_on_work_and_memory() {
    let e = scenario::embedded("paper-random-dos").unwrap();
    let with = |pairs: &[(&str, &str)]| {
        let set = pairs.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect();
        scenario::load(e.name, e.text, &Overrides { set, ..Overrides::default() })
    };
    let err = with(&[("steps", "1000000000")]).unwrap_err().to_string();
    assert_has(&err, &["steps", "must be from 1 to 10000000"]);
    let err = with(&[("steps", "6000000")]).unwrap_err().to_string();
    assert_has(&err, &["steps", "rows", "more than the 20000000 allowed"]);
    let far = with(&[("attack.dos.random.to", "1000000000"), ("attack.dos.random.p_start", "1.0")]).unwrap();
    let last = far.attack.dos.intervals().last().map(|i| i.off).unwrap();
    assert!(last <= far.steps + 1, "an attack drawn after the run: {last}");
    let ring = scenario::embedded("ring64").unwrap();
    let ring_with = |pairs: &[(&str, &str)]| {
        let set = pairs.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect();
        scenario::load(ring.name, ring.text, &Overrides { set, ..Overrides::default() }).unwrap_err().to_string()
    };
    let err = ring_with(&[("topology.kind", "\"complete\""), ("topology.n", "300")]);
    assert_has(&err, &["topology.n", "links, more than the 65536 allowed"]);
    assert_has(&ring_with(&[("topology.n", "100000")]), &["topology.n", "must be from 1 to 4096"]);
}

/// Guards DoS intervals: each is exactly [on, off) — three values were once
/// cut to two without a word; now refused with the file and line.
#[test]
fn an_interval_has_two_steps() {
    let e = scenario::embedded("paper").unwrap();
    for bad in ["[[2, 3, 4]]", "[[2]]"] {
        let set = vec![("attack.dos.intervals".to_owned(), bad.to_owned())];
        let err = scenario::load(e.name, e.text, &Overrides { set, ..Overrides::default() }).unwrap_err().to_string();
        assert_has(&err, &["an interval is [on, off), two steps"]);
    }
}

/// Guards finding 11 of issue 20: a generated topology whose `n` is out of
/// range, or that cannot be generated at all, is one problem with its
/// field, not followed by a "follower N is not defined" for every pinned
/// follower and attack (ring64 with `topology.n = 100000` once gave 17 of
/// them); the checks that name no follower (the leader, say) still report.
#[test]
fn a_graph_without_followers_is_one_problem() {
    let ring = scenario::embedded("ring64").unwrap();
    let load = |pairs: &[(&str, &str)]| {
        let set = pairs.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect();
        scenario::load(ring.name, ring.text, &Overrides { set, ..Overrides::default() }).unwrap_err()
    };
    for n in ["100000", "0", "-3"] {
        let e = load(&[("topology.n", n)]);
        assert_eq!(e.issues.len(), 1, "n = {n}: {e}");
        assert_has(&e.to_string(), &["topology.n", "must be from 1 to 4096", "(as set by `--set topology.n="]);
    }
    for bad in [&[("topology.kind", "\"hexagon\"")][..], &[("topology.n", "5000"), ("topology.kind", "\"complete\"")]] {
        let e = load(bad);
        assert_eq!(e.issues.len(), 1, "{bad:?}: {e}");
    }
    let e = load(&[("topology.n", "100000"), ("leader.output", "\"sin(q)\"")]);
    assert_eq!(e.issues.len(), 2, "{e}");
    assert_has(&e.to_string(), &["leader.output", "topology.n"]);
    assert!(!e.to_string().contains("is not defined"), "{e}");
}

/// Guards finding 11 of issue 20 in files: a follower that lists 0 among
/// those it hears is told that 0 is the leader and that a follower hearing
/// it is listed in `pinned`.
#[test]
fn hearing_the_leader_is_pinning() {
    let msg = error(&edit("2 = [1] }", "2 = [1, 0] }"));
    assert_has(&msg, &["topology.hears.2[1]", "0 is the leader", "`pinned`"]);
}
