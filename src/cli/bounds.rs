//! The ranges of the command line's numbers and paths, checked before anything is written.
//!
//! Every failure is invalid input (exit 2) and names the option, the value and what is
//! allowed. Whole numbers are checked by clap value parsers (so `--seed -1` gets this range,
//! not clap's "unexpected argument"), decimals by [`decimal`] once parsed (clap reads `1e999`
//! as infinity; the check rejects it).
use std::fmt::Display;
use std::path::Path;

/// Largest seed: 2^53, the largest whole number a JSON reader holding doubles keeps exactly.
/// A step's seeds are `seed + k` with `k` below a few thousand, so they never wrap either.
pub const MAX_SEED: u64 = 1 << 53;

/// Most seeds (simulations) a step or a setting may ask for.
pub const MAX_SEED_COUNT: u64 = 1024;

/// Most balls a `demcal bench` pour may hold.
pub const MAX_BENCH_BALLS: u64 = 1_000_000;

/// A whole number in `lo..=hi`, for clap; `what` says what it counts.
fn whole(s: &str, lo: u64, hi: u64, what: &str) -> Result<u64, String> {
    let allowed = || format!("{what}: a whole number from {lo} to {hi}");
    match s.trim().parse::<i128>() {
        Ok(v) if (i128::from(lo)..=i128::from(hi)).contains(&v) => {
            u64::try_from(v).map_err(|_| allowed())
        }
        Ok(_) => Err(format!("out of range; {}", allowed())),
        Err(_) => Err(format!("not a whole number; {}", allowed())),
    }
}

/// `--seed`: 0 to [`MAX_SEED`].
pub fn seed(s: &str) -> Result<u64, String> {
    whole(s, 0, MAX_SEED, "a seed").map_err(|e| format!("{e} (2^53)"))
}

/// `--seeds`, `--max-seeds`: 1 to [`MAX_SEED_COUNT`].
pub fn seed_count(s: &str) -> Result<usize, String> {
    whole(s, 1, MAX_SEED_COUNT, "a number of seeds").map(|n| n as usize)
}

/// `--seeds` of `demcal tradeoff` (kept a `u64` there): 1 to [`MAX_SEED_COUNT`].
pub fn seed_count_u64(s: &str) -> Result<u64, String> {
    whole(s, 1, MAX_SEED_COUNT, "a number of seeds")
}

/// `--sizes` of `demcal bench`: 1 to [`MAX_BENCH_BALLS`] balls.
pub fn balls(s: &str) -> Result<usize, String> {
    whole(s, 1, MAX_BENCH_BALLS, "a number of balls").map(|n| n as usize)
}

/// A finite decimal `v` of option `flag` in `[lo, hi]`, `unit` for the message.
pub fn decimal(flag: &str, v: f64, (lo, hi): (f64, f64), unit: &str) -> anyhow::Result<()> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        return Ok(());
    }
    Err(crate::invalid_input(anyhow::anyhow!(
        "{flag} = {}: must be a finite number from {} to {}{unit}",
        Shortest(v),
        Shortest(lo),
        Shortest(hi)
    )))
}

/// A number in its shortest exact form, in scientific notation when it is large or small.
struct Shortest(f64);

impl Display for Shortest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        if v != 0.0 && v.is_finite() && !(1e-3..1e6).contains(&v.abs()) {
            write!(f, "{v:e}")
        } else {
            write!(f, "{v}")
        }
    }
}

/// Fails when the output directory `dir` of `flag` exists as something else than a
/// directory (checked before any directory is created).
pub fn not_a_file(flag: &str, dir: &Path) -> anyhow::Result<()> {
    match std::fs::metadata(dir) {
        Ok(m) if !m.is_dir() => Err(crate::invalid_input(anyhow::anyhow!(
            "{flag} {}: exists and is not a directory; it must be a directory demcal can \
             create or write into",
            dir.display()
        ))),
        _ => Ok(()),
    }
}

/// An output directory named by `flag`: an existing directory, or one that can be created
/// now (so a bad `--out` is invalid input before any simulation, not a failure after them).
pub fn out_dir(flag: &str, dir: &Path) -> anyhow::Result<()> {
    let bad = |why: String| {
        crate::invalid_input(anyhow::anyhow!(
            "{flag} {}: {why}; it must be a directory demcal can create or write into",
            dir.display()
        ))
    };
    if dir.as_os_str().is_empty() {
        return Err(bad("empty path".into()));
    }
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(_) => Err(bad("exists and is not a directory".into())),
        Err(_) => std::fs::create_dir_all(dir).map_err(|e| bad(format!("cannot be created ({e})"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_and_counts_are_bounded() {
        assert_eq!(seed("0"), Ok(0));
        assert_eq!(seed("9007199254740992"), Ok(MAX_SEED));
        for bad in [
            "-1",
            "9007199254740993",
            "18446744073709551615",
            "1e3",
            "x",
            "",
        ] {
            let e = seed(bad).expect_err(bad);
            assert!(e.contains("2^53"), "{bad}: {e}");
        }
        assert_eq!(seed_count("1024"), Ok(1024));
        for bad in ["0", "-1", "1025", "1099511627776", "18446744073709551615"] {
            let e = seed_count(bad).expect_err(bad);
            assert!(e.contains("from 1 to 1024"), "{bad}: {e}");
        }
    }

    #[test]
    fn decimals_name_the_flag_and_the_range() {
        assert!(decimal("--x", 1.0, (0.0, 2.0), " deg").is_ok());
        for v in [f64::NAN, f64::INFINITY, -1.0, 3.0] {
            let e = decimal("--x", v, (0.0, 2.0), " deg").expect_err("out");
            let text = format!("{e:#}");
            assert!(
                text.contains("--x") && text.contains("from 0 to 2 deg"),
                "{text}"
            );
        }
    }
}
