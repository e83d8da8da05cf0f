//! Structured fuzzing of every reader on stable Rust (issue 16): each target's seeds are mutated
//! (see `mutate.rs`) and handed to the reader as the command line would; an input must give a
//! value or a clean error, never a panic, an allocation beyond [`PEAK_LIMIT`] or a hang.
//!
//! `cargo test --test fuzz` runs a short pass ([`DEFAULT_INPUTS`] inputs per target) in CI;
//! `tools/fuzz.sh` runs 10⁶ per target and records the table in `FUZZING.md`. Knobs:
//! `CAMREG_FUZZ_INPUTS` (inputs per target), `CAMREG_FUZZ_SEED`, `CAMREG_FUZZ_TARGETS`
//! (comma-separated names), `CAMREG_FUZZ_REPORT` (a Markdown table is written there).
//! A failing input is kept in `target/fuzz-findings/` to become a regression test.

mod mutate;
mod targets;

use std::alloc::{GlobalAlloc, Layout, System};
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering::Relaxed};
use std::time::{Duration, Instant};

/// Inputs per target in the CI pass.
const DEFAULT_INPUTS: u64 = 1500;
/// Live heap one input may reach: the seeds are a few kB, so more is a blow-up.
const PEAK_LIMIT: usize = 512 << 20;
/// An allocation larger than this is refused outright (fallible reservations see an error,
/// infallible ones abort with the input on disk), so a bomb cannot take the machine down;
/// below it, a large allocation is recorded as a finding and the run goes on.
const REFUSE_ABOVE: usize = 12 << 30;
/// One input running this long is a hang (no timing is asserted below this).
const HANG: Duration = Duration::from_secs(120);

/// Counts live heap bytes and their peak, for the memory bound of each input.
struct Tracking;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static REFUSED: AtomicBool = AtomicBool::new(false);

fn grow(n: usize) {
    let now = LIVE.fetch_add(n, Relaxed) + n;
    PEAK.fetch_max(now, Relaxed);
}

unsafe impl GlobalAlloc for Tracking {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if l.size() > REFUSE_ABOVE {
            REFUSED.store(true, Relaxed);
            return std::ptr::null_mut();
        }
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            grow(l.size());
        }
        p
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        if l.size() > REFUSE_ABOVE {
            REFUSED.store(true, Relaxed);
            return std::ptr::null_mut();
        }
        let p = unsafe { System.alloc_zeroed(l) };
        if !p.is_null() {
            grow(l.size());
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        LIVE.fetch_sub(l.size(), Relaxed);
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        if new > REFUSE_ABOVE {
            REFUSED.store(true, Relaxed);
            return std::ptr::null_mut();
        }
        let q = unsafe { System.realloc(p, l, new) };
        if !q.is_null() {
            LIVE.fetch_sub(l.size(), Relaxed);
            grow(new);
        }
        q
    }
}

#[global_allocator]
static ALLOC: Tracking = Tracking;

/// The heap counters are global: the tests that read them take turns.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// What one target did.
#[derive(Debug, Default)]
struct Tally {
    inputs: u64,
    accepted: u64,
    refused: u64,
    panics: Vec<String>,
    over_memory: Vec<String>,
    max_time: Duration,
    total_time: Duration,
    max_peak: usize,
}

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.replace('_', "").parse::<f64>().ok())
        .map_or(default, |v| v as u64)
}

fn findings_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/fuzz-findings")
}

#[test]
fn every_reader_survives_mutated_files() {
    let _one_at_a_time = SERIAL.lock();
    let inputs = env_u64("CAMREG_FUZZ_INPUTS", DEFAULT_INPUTS);
    let seed = env_u64("CAMREG_FUZZ_SEED", 1);
    let only: Option<Vec<String>> = std::env::var("CAMREG_FUZZ_TARGETS")
        .ok()
        .map(|s| s.split(',').map(|t| t.trim().to_lowercase()).collect());
    let work = tempfile::tempdir().unwrap();
    let targets = targets::all(&work.path().join("seeds"));
    // panics of the readers are counted and kept, not printed 10⁶ times; the harness's own
    // still print
    static FUZZING: AtomicBool = AtomicBool::new(false);
    let last_panic = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    {
        let last = last_panic.clone();
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !FUZZING.load(Relaxed) {
                return default(info);
            }
            if let Ok(mut l) = last.lock() {
                *l = format!("{info}");
            }
        }));
    }
    // the watchdog: an input that runs past HANG ends the run, naming it
    static STARTED_MS: AtomicU64 = AtomicU64::new(0);
    let epoch = Instant::now();
    std::thread::spawn(move || loop {
        std::thread::sleep(Duration::from_secs(1));
        let s = STARTED_MS.load(Relaxed);
        if s > 0 && epoch.elapsed().as_millis() as u64 - s > HANG.as_millis() as u64 {
            eprintln!("fuzz: an input has run past {HANG:?}: it is left as target/fuzz-findings/running.*");
            std::process::abort();
        }
    });
    let mut report = vec![
        format!("Inputs per target: {inputs}, seed {seed}.\n"),
        "| target | seeds | inputs | read | refused | panics | over memory | max ms | mean µs | peak MiB |".into(),
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |".into(),
    ];
    let mut failures = Vec::new();
    std::fs::create_dir_all(findings_dir()).unwrap();
    for t in &targets {
        if only
            .as_ref()
            .is_some_and(|o| !o.iter().any(|n| t.name.to_lowercase().contains(n)))
        {
            continue;
        }
        let dir = work.path().join(t.name.replace(' ', "_"));
        std::fs::create_dir_all(&dir).unwrap();
        // the seeds must read: otherwise the target fuzzes an error path only
        for (k, s) in t.seeds.iter().enumerate() {
            if let Err(e) = (t.run)(&dir, s.ext, &s.bytes) {
                panic!("{} seed {k} ({}) does not read: {e}", t.name, s.ext);
            }
        }
        let mut m = mutate::Mutator::new(seed ^ fxhash(t.name), t.dict);
        let mut tally = Tally::default();
        let max_len = t.seeds.iter().map(|s| s.bytes.len()).max().unwrap_or(0) * 4 + 4096;
        for i in 0..inputs {
            let k = (i as usize) % t.seeds.len();
            let other = &t.seeds[(k + 1) % t.seeds.len()].bytes;
            let s = &t.seeds[k];
            let bytes = m.mutate(&s.bytes, other, max_len);
            let running = findings_dir().join(format!("running.{}", s.ext));
            // the input on disk before it is read, in case it aborts the process
            if i % 64 == 0 || inputs <= 100_000 {
                let _ = std::fs::write(&running, &bytes);
            }
            PEAK.store(LIVE.load(Relaxed), Relaxed);
            REFUSED.store(false, Relaxed);
            let base = LIVE.load(Relaxed);
            let t0 = Instant::now();
            STARTED_MS.store(epoch.elapsed().as_millis() as u64 + 1, Relaxed);
            FUZZING.store(true, Relaxed);
            let r = std::panic::catch_unwind(AssertUnwindSafe(|| (t.run)(&dir, s.ext, &bytes)));
            FUZZING.store(false, Relaxed);
            STARTED_MS.store(0, Relaxed);
            let dt = t0.elapsed();
            let peak = PEAK.load(Relaxed).saturating_sub(base);
            tally.inputs += 1;
            tally.total_time += dt;
            tally.max_time = tally.max_time.max(dt);
            tally.max_peak = tally.max_peak.max(peak);
            let keep = |why: &str| {
                let name = format!("{}-{}-{i}.{}", t.name.replace(' ', "_"), why, s.ext);
                let _ = std::fs::write(findings_dir().join(&name), &bytes);
                name
            };
            match r {
                Ok(Ok(())) => tally.accepted += 1,
                Ok(Err(_)) => tally.refused += 1,
                Err(_) => {
                    let msg = last_panic.lock().map(|m| m.clone()).unwrap_or_default();
                    tally.panics.push(format!("{}: {msg}", keep("panic")));
                }
            }
            if peak > PEAK_LIMIT || REFUSED.load(Relaxed) {
                tally
                    .over_memory
                    .push(format!("{} ({} MiB)", keep("memory"), peak >> 20));
            }
        }
        report.push(format!(
            "| {} | {} | {} | {} | {} | {} | {} | {:.1} | {:.0} | {:.1} |",
            t.name,
            t.seeds.len(),
            tally.inputs,
            tally.accepted,
            tally.refused,
            tally.panics.len(),
            tally.over_memory.len(),
            tally.max_time.as_secs_f64() * 1e3,
            tally.total_time.as_secs_f64() * 1e6 / tally.inputs.max(1) as f64,
            tally.max_peak as f64 / (1 << 20) as f64,
        ));
        eprintln!("{}", report.last().unwrap());
        for p in tally.panics.iter().take(5) {
            failures.push(format!("{} panicked: {p}", t.name));
        }
        for o in tally.over_memory.iter().take(5) {
            failures.push(format!(
                "{} allocated past {} MiB: {o}",
                t.name,
                PEAK_LIMIT >> 20
            ));
        }
    }
    let table = report.join("\n");
    eprintln!("{table}");
    if let Ok(path) = std::env::var("CAMREG_FUZZ_REPORT") {
        std::fs::write(path, format!("{table}\n")).unwrap();
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// A stable hash of a name (so each target has its own input stream for one seed).
fn fxhash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

/// The inputs the fuzzing found, rebuilt from the seeds byte for byte: each must stay a clean
/// error within the memory bound.
#[test]
fn what_the_fuzzing_found_stays_fixed() {
    let _one_at_a_time = SERIAL.lock();
    let work = tempfile::tempdir().unwrap();
    let targets = targets::all(&work.path().join("seeds"));
    let target = |name: &str| targets.iter().find(|t| t.name == name).unwrap();
    let patched = |t: &targets::Target, k: usize, find: &[u8], with: &[u8]| {
        let b = &t.seeds[k].bytes;
        let at = b
            .windows(find.len())
            .position(|w| w == find)
            .unwrap_or_else(|| panic!("{}: {find:?} not in seed {k}", t.name));
        let mut out = b[..at].to_vec();
        out.extend(with);
        out.extend(&b[at + find.len()..]);
        out
    };
    let pcd = target("PCD");
    let obj = target("OBJ");
    let nifti = target("NIfTI");
    let dicom = target("DICOM");
    let bag = target("ROS bag");
    let mut nii = nifti.seeds[0].bytes.clone();
    nii[108..112].copy_from_slice(&1.744e28f32.to_le_bytes());
    let ply = target("PLY");
    let cases: Vec<(&str, &targets::Target, &str, Vec<u8>)> = vec![
        // ply-rs reserved every declared record before reading one
        (
            "PLY element vertex 10⁸",
            ply,
            "ply",
            patched(ply, 1, b"element vertex 24", b"element vertex 100000000"),
        ),
        // COUNT × SIZE overflowed the record stride
        (
            "PCD COUNT 2⁶²",
            pcd,
            "pcd",
            patched(pcd, 0, b"COUNT 1", b"COUNT 4611686018427387904"),
        ),
        // tobj multiplies a texture index unchecked
        (
            "OBJ vt index 2⁶³−1",
            obj,
            "obj",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/9223372036854775807 2/1 3/1\n".to_vec(),
        ),
        // vox_offset + voxel bytes overflowed
        ("NIfTI vox_offset 1.7e28", nifti, "nii", nii),
        // an unknown VR: the parser read a value byte as a 4 GiB length and zero-filled it
        (
            "DICOM VR `-0`",
            dicom,
            "dcm",
            patched(dicom, 0, b"\x02\x00\x02\x00UI", b"\x02\x00\x02\x00-0"),
        ),
        // a chunk claiming 1 GiB reserved it up front
        ("bag chunk of 1 GiB", bag, "bag", {
            let mut b = bag.seeds[1].bytes.clone();
            let at = b.windows(5).position(|w| w == b"size=").unwrap() + 5;
            b[at..at + 4].copy_from_slice(&(1u32 << 30).to_le_bytes());
            b
        }),
    ];
    for (what, t, ext, bytes) in cases {
        let dir = work.path().join("replay");
        std::fs::create_dir_all(&dir).unwrap();
        PEAK.store(LIVE.load(Relaxed), Relaxed);
        let base = LIVE.load(Relaxed);
        let r = std::panic::catch_unwind(AssertUnwindSafe(|| (t.run)(&dir, ext, &bytes)));
        let peak = PEAK.load(Relaxed).saturating_sub(base);
        match r {
            Ok(Err(e)) => eprintln!("{what}: {e}"),
            Ok(Ok(())) => panic!("{what}: read as valid"),
            Err(_) => panic!("{what}: panicked"),
        }
        assert!(peak < 64 << 20, "{what}: {} MiB", peak >> 20);
    }
}
