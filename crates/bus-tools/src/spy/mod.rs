//! `dualarm spy`: lcm-spy with the stack's types, out of the box.
//!
//! lcm-spy finds a message's type by its fingerprint among the classes on its classpath. The
//! Java classes of `lcmtypes/*.lcm` (embedded in this binary at build time) are generated with
//! `lcm-gen -j`, compiled against the installed `lcm.jar` and packed into
//! `dualarm-types.jar`, cached as [`CACHE_LOCATION`] says ([`cache_root`]; the hash of the
//! `.lcm` texts names the folder, so an edited `.lcm` file gets a new jar). Then `lcm.spy.Spy` is started
//! directly (Debian's `lcm-spy` script passes `-Xincgc`, which JDK 17 rejects), with
//! `jchart2d.jar` on the classpath when it is installed (the field viewer's charts).
//!
//! `--check` runs `SpyCheck.java` (compiled once into the same cache) instead: it listens to
//! every channel for `--seconds`, decodes each message with the class lcm-spy's
//! `LCMTypeDatabase` finds for it, and reports per channel the type, the message count and how
//! many failed to decode. Exit 1 if any failed, if a channel's type was not found, or if
//! nothing was heard. liblcm's `LCM_SELF_TEST` channel (every C client publishes on it when
//! it starts) is not the stack's and is left out.

use std::io::{BufRead as _, BufReader, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow, bail};

use crate::dynamic::LCM_SOURCES;

/// Debian's liblcm-java.
pub const LCM_JAR: &str = "/usr/share/java/lcm.jar";
/// Debian's libjchart2d-java (optional: lcm-spy's field charts).
pub const JCHART2D_JAR: &str = "/usr/share/java/jchart2d.jar";

const CHECK_SOURCE: &str = include_str!("SpyCheck.java");

/// `dualarm spy` as parsed from the command line.
#[derive(Debug, Clone)]
pub struct SpyOptions {
    pub lcm_url: Option<String>,
    /// Headless: report channels, types and decode failures, then exit.
    pub check: bool,
    /// How long `--check` listens.
    pub seconds: f64,
    /// Print the classpath (lcm.jar, the types, jchart2d) and exit.
    pub classpath: bool,
}

/// The cached Java side: the types' jar and the check program's class folder.
#[derive(Debug, Clone)]
pub struct JavaTypes {
    pub jar: PathBuf,
    pub check_classes: PathBuf,
}

impl JavaTypes {
    /// lcm.jar, the types, and jchart2d when installed.
    pub fn classpath(&self) -> String {
        let mut parts = vec![LCM_JAR.to_string(), self.jar.display().to_string()];
        if Path::new(JCHART2D_JAR).is_file() {
            parts.push(JCHART2D_JAR.to_string());
        }
        parts.join(":")
    }
}

/// FNV-1a, 64 bits: a cache key that stays the same across Rust versions.
fn fnv1a(parts: &[&[u8]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for part in parts {
        for &b in *part {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        // Separates ("ab", "c") from ("a", "bc").
        h ^= 0xff;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The cache key of the current sources.
fn sources_hash() -> u64 {
    hash_sources(CHECK_SOURCE, LCM_SOURCES)
}

fn hash_sources(check_source: &str, lcm_sources: &[(&str, &str)]) -> u64 {
    let mut parts: Vec<&[u8]> = vec![check_source.as_bytes()];
    for (name, text) in lcm_sources {
        parts.push(name.as_bytes());
        parts.push(text.as_bytes());
    }
    fnv1a(&parts)
}

/// Where the jar is cached, as the help text and the README say it ([`cache_root_for`]).
pub const CACHE_LOCATION: &str = "\
the jar is cached as <cache>/<hash of the .lcm texts>/dualarm-types.jar (an edited .lcm file
gets a new one), <cache> being target/dualarm-spy when dualarm runs from a cargo target
folder (target/release/dualarm), else $XDG_CACHE_HOME/dualarm/spy, else
~/.cache/dualarm/spy (an installed dualarm); --classpath prints the jar's path.";

/// The cache folder of this binary ([`cache_root_for`] with its path and environment).
pub fn cache_root() -> PathBuf {
    cache_root_for(
        std::env::current_exe().ok().as_deref(),
        std::env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()),
        std::env::var_os("HOME").filter(|d| !d.is_empty()),
    )
}

/// `<target>/dualarm-spy` when `exe` lies in a cargo target folder (marked by its
/// CACHEDIR.TAG, at most three levels up: `target/release/dualarm`), else
/// `$XDG_CACHE_HOME/dualarm/spy`, else `$HOME/.cache/dualarm/spy` (the temporary folder
/// without either).
pub fn cache_root_for(
    exe: Option<&Path>,
    xdg_cache_home: Option<std::ffi::OsString>,
    home: Option<std::ffi::OsString>,
) -> PathBuf {
    if let Some(exe) = exe {
        for dir in exe.ancestors().skip(1).take(3) {
            if dir.join("CACHEDIR.TAG").is_file() {
                return dir.join("dualarm-spy");
            }
        }
    }
    let base = xdg_cache_home
        .map(PathBuf::from)
        .or_else(|| home.map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir);
    base.join("dualarm").join("spy")
}

fn run_tool(cmd: &mut Command, package: &str) -> anyhow::Result<()> {
    let name = cmd.get_program().to_string_lossy().into_owned();
    let out = cmd.output().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            anyhow!("`{name}` not found: install Debian package {package}")
        } else {
            anyhow!("running `{name}`: {e}")
        }
    })?;
    if !out.status.success() {
        bail!(
            "`{name}` failed ({}):\n{}{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(())
}

fn java_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let path = entry?.path();
        if path.is_dir() {
            out.extend(java_files(&path)?);
        } else if path.extension().is_some_and(|x| x == "java") {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

/// Generates and compiles everything into `dir`.
fn build(dir: &Path) -> anyhow::Result<()> {
    let src = dir.join("lcm");
    let java = dir.join("java");
    let classes = dir.join("classes");
    let check = dir.join("check");
    for d in [&src, &java, &classes, &check] {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let mut lcm_files = Vec::new();
    for (name, text) in LCM_SOURCES {
        let p = src.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
        lcm_files.push(p);
    }
    run_tool(
        Command::new("lcm-gen")
            .arg("-j")
            .arg("--jpath")
            .arg(&java)
            .args(&lcm_files),
        "liblcm-bin",
    )?;
    run_tool(
        Command::new("javac")
            .args(["-nowarn", "-encoding", "UTF-8", "-cp", LCM_JAR, "-d"])
            .arg(&classes)
            .args(java_files(&java)?),
        "default-jdk-headless",
    )?;
    let jar = dir.join("dualarm-types.jar");
    run_tool(
        Command::new("jar")
            .arg("cf")
            .arg(&jar)
            .arg("-C")
            .arg(&classes)
            .arg("."),
        "default-jdk-headless",
    )?;
    let check_src = check.join("SpyCheck.java");
    std::fs::write(&check_src, CHECK_SOURCE)
        .with_context(|| format!("writing {}", check_src.display()))?;
    run_tool(
        Command::new("javac")
            .args(["-nowarn", "-encoding", "UTF-8", "-cp", LCM_JAR, "-d"])
            .arg(&check)
            .arg(&check_src),
        "default-jdk-headless",
    )?;
    Ok(())
}

/// The cached jar of the current `.lcm` sources, built first if needed. Concurrent callers
/// each build in a folder of their own and the first rename wins.
pub fn java_types() -> anyhow::Result<JavaTypes> {
    if !Path::new(LCM_JAR).is_file() {
        bail!("{LCM_JAR} not found: install Debian package liblcm-java");
    }
    let root = cache_root();
    let dir = root.join(format!("{:016x}", sources_hash()));
    let types = JavaTypes {
        jar: dir.join("dualarm-types.jar"),
        check_classes: dir.join("check"),
    };
    if types.jar.is_file() && types.check_classes.join("SpyCheck.class").is_file() {
        return Ok(types);
    }
    std::fs::create_dir_all(&root).with_context(|| format!("creating {}", root.display()))?;
    let tmp = root.join(format!(".build-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    eprintln!(
        "spy: building the Java classes of {} .lcm files into {}",
        LCM_SOURCES.len(),
        dir.display()
    );
    let built = build(&tmp);
    if let Err(e) = built {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    if std::fs::rename(&tmp, &dir).is_err() {
        // Someone else finished first: theirs is as good.
        let _ = std::fs::remove_dir_all(&tmp);
        if !types.jar.is_file() {
            bail!("could not place the Java classes in {}", dir.display());
        }
    }
    Ok(types)
}

fn url(opts: &SpyOptions) -> String {
    lcm::effective_url(opts.lcm_url.as_deref())
}

/// One channel of a `--check`.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedChannel {
    pub channel: String,
    /// The Java class lcm-spy found, `None` when none has the fingerprint.
    pub type_name: Option<String>,
    pub messages: u64,
    pub undecodable: u64,
    pub first_error: String,
    /// Untyped because of the previous message set (before stack ids): that type's name.
    pub older_format: Option<&'static str>,
}

/// Parses a `RESULT` line of SpyCheck.
fn parse_result(line: &str) -> Option<CheckedChannel> {
    let mut w = line.strip_prefix("RESULT\t")?.splitn(5, '\t');
    let channel = w.next()?.to_string();
    let type_name = Some(w.next()?).filter(|t| *t != "-").map(str::to_string);
    let messages = w.next()?.parse().ok()?;
    let undecodable = w.next()?.parse().ok()?;
    let first_error = w.next().unwrap_or("").to_string();
    // SpyCheck names the fingerprint it has no class for.
    let older_format = first_error
        .strip_prefix("no class for fingerprint 0x")
        .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        .and_then(lcmtypes::legacy::older_type);
    Some(CheckedChannel {
        older_format,
        channel,
        type_name,
        messages,
        undecodable,
        first_error,
    })
}

fn check(types: &JavaTypes, url: &str, seconds: f64) -> anyhow::Result<i32> {
    let classpath = format!("{}:{}", types.classpath(), types.check_classes.display());
    let mut child = Command::new("java")
        .arg("-Djava.awt.headless=true")
        .arg("-cp")
        .arg(&classpath)
        .arg("SpyCheck")
        .arg(url)
        .arg(seconds.to_string())
        .env("CLASSPATH", &classpath)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        // Java LCM's chatter ("LCM: TTL set to zero, ..."): shown only when the check fails.
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| anyhow!("starting java (Debian package default-jdk-headless): {e}"))?;
    let stderr = child.stderr.take();
    let stderr_text = std::thread::spawn(move || {
        let mut text = String::new();
        if let Some(mut e) = stderr {
            let _ = std::io::Read::read_to_string(&mut e, &mut text);
        }
        text
    });
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow!("no stdout from java"))?;
    // Lines through a thread, so a hung JVM can be killed at a deadline (it ends by itself
    // after `seconds`).
    let (tx, rx) = crossbeam_channel::unbounded();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs_f64(seconds) + Duration::from_secs(60);
    let mut results = Vec::new();
    let mut ended = false;
    loop {
        match rx.recv_deadline(deadline) {
            Ok(line) => {
                if let Some(u) = line.strip_prefix("LISTENING ") {
                    println!("spy --check: listening on {u} for {seconds} s");
                    let _ = std::io::stdout().flush();
                } else if line == "END" {
                    ended = true;
                } else if let Some(r) = parse_result(&line) {
                    results.push(r);
                }
            }
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => {
                let _ = child.kill();
                break;
            }
        }
    }
    let status = child.wait().context("waiting for java")?;
    let java_stderr = stderr_text.join().unwrap_or_default();
    if !ended {
        bail!("the Java check did not finish ({status}):\n{java_stderr}");
    }
    print_check(&results);
    let total: u64 = results.iter().map(|r| r.messages).sum();
    let undecodable: u64 = results.iter().map(|r| r.undecodable).sum();
    let untyped: Vec<&str> = results
        .iter()
        .filter(|r| r.type_name.is_none())
        .map(|r| r.channel.as_str())
        .collect();
    if total == 0 {
        println!("spy --check: FAILED: no message heard on {url} in {seconds} s");
        return Ok(1);
    }
    if undecodable > 0 || !untyped.is_empty() {
        let mut why = Vec::new();
        if undecodable > 0 {
            why.push(format!("{undecodable} messages failed to decode"));
        }
        let (older, unknown): (Vec<&CheckedChannel>, Vec<&CheckedChannel>) = results
            .iter()
            .filter(|r| r.type_name.is_none())
            .partition(|r| r.older_format.is_some());
        if !unknown.is_empty() {
            let names: Vec<&str> = unknown.iter().map(|r| r.channel.as_str()).collect();
            why.push(format!("no type found for {}", names.join(", ")));
        }
        if !older.is_empty() {
            let names: Vec<&str> = older.iter().map(|r| r.channel.as_str()).collect();
            why.push(format!(
                "{} messages {}",
                names.join(", "),
                lcmtypes::legacy::LIVE_NOTE
            ));
        }
        println!("spy --check: FAILED: {}", why.join("; "));
        return Ok(1);
    }
    println!(
        "spy --check: ok: {total} messages on {} channels, every one decoded by lcm-spy's type database",
        results.len()
    );
    Ok(0)
}

fn print_check(results: &[CheckedChannel]) {
    let width = results
        .iter()
        .map(|r| r.channel.len())
        .max()
        .unwrap_or(7)
        .max(7);
    println!(
        "  {:<width$}  {:<32}  {:>9}  {:>11}",
        "channel", "type", "messages", "undecodable"
    );
    for r in results {
        let type_name = match (&r.type_name, r.older_format) {
            (Some(t), _) => t.clone(),
            (None, Some(old)) => format!("(older format: {old})"),
            (None, None) => "(no type)".to_string(),
        };
        let mut line = format!(
            "  {:<width$}  {:<32}  {:>9}  {:>11}",
            r.channel, type_name, r.messages, r.undecodable
        );
        if !r.first_error.is_empty() {
            line.push_str(&format!("  first error: {}", r.first_error));
        }
        println!("{line}");
    }
}

/// Runs `dualarm spy`; returns the exit code (the GUI replaces this process).
pub fn run(opts: &SpyOptions) -> anyhow::Result<i32> {
    let types = java_types()?;
    if opts.classpath {
        println!("{}", types.classpath());
        return Ok(0);
    }
    let url = url(opts);
    if opts.check {
        return check(&types, &url, opts.seconds);
    }
    if std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
        bail!(
            "lcm-spy needs a display (DISPLAY is not set); `dualarm spy --check` works without one"
        );
    }
    let classpath = types.classpath();
    if !Path::new(JCHART2D_JAR).is_file() {
        eprintln!(
            "spy: {JCHART2D_JAR} not found: the field viewer's charts need Debian package libjchart2d-java"
        );
    }
    eprintln!("spy: java -cp {classpath} lcm.spy.Spy -l {url}");
    use std::os::unix::process::CommandExt as _;
    let err = Command::new("java")
        .arg("-cp")
        .arg(&classpath)
        .arg("lcm.spy.Spy")
        .arg("-l")
        .arg(&url)
        .env("CLASSPATH", &classpath)
        .exec();
    Err(anyhow!(
        "starting java (Debian package default-jdk-headless): {err}"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn result_lines_parse() {
        let r = parse_result("RESULT\tEE_STATE\tdualarm.ee_state_t\t120\t0\t").unwrap();
        assert_eq!(r.channel, "EE_STATE");
        assert_eq!(r.type_name.as_deref(), Some("dualarm.ee_state_t"));
        assert_eq!((r.messages, r.undecodable), (120, 0));
        let r = parse_result("RESULT\tFOO\t-\t3\t3\tno class for fingerprint 0x1").unwrap();
        assert_eq!(r.type_name, None);
        assert_eq!(r.first_error, "no class for fingerprint 0x1");
        assert_eq!(r.older_format, None);
        // A type of the message set before stack ids is named.
        let (fingerprint, name) = lcmtypes::legacy::OLDER_FORMAT[0];
        let line = format!(
            "RESULT\tLEFT_ARM_STATUS\t-\t2\t2\tno class for fingerprint 0x{fingerprint:016x}"
        );
        assert_eq!(parse_result(&line).unwrap().older_format, Some(name));
        assert!(parse_result("LISTENING x").is_none());
    }

    #[test]
    fn the_cache_is_the_target_folders_else_the_users_as_the_docs_say() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("target");
        std::fs::create_dir_all(target.join("release")).unwrap();
        std::fs::write(
            target.join("CACHEDIR.TAG"),
            "Signature: 8a477f597d28d172789f06886806bc55",
        )
        .unwrap();
        let exe = target.join("release/dualarm");
        let (xdg, home) = (Some("/x/cache".into()), Some("/home/u".into()));
        assert_eq!(
            cache_root_for(Some(&exe), xdg.clone(), home.clone()),
            target.join("dualarm-spy")
        );
        let installed = dir.path().join("bin/dualarm");
        assert_eq!(
            cache_root_for(Some(&installed), xdg, home.clone()),
            Path::new("/x/cache/dualarm/spy")
        );
        assert_eq!(
            cache_root_for(Some(&installed), None, home),
            Path::new("/home/u/.cache/dualarm/spy")
        );
        // The README says the same as the help text.
        let readme =
            std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../README.md"))
                .unwrap();
        let flat = |t: &str| t.split_whitespace().collect::<Vec<_>>().join(" ");
        for part in [
            "target/dualarm-spy",
            "$XDG_CACHE_HOME/dualarm/spy",
            "~/.cache/dualarm/spy",
        ] {
            assert!(CACHE_LOCATION.contains(part), "{part}");
            assert!(flat(&readme).contains(part), "README: {part}");
        }
    }

    #[test]
    fn the_cache_key_follows_every_source() {
        assert_ne!(fnv1a(&[b"ab", b"c"]), fnv1a(&[b"a", b"bc"]));
        let key = sources_hash();
        assert_eq!(key, hash_sources(CHECK_SOURCE, LCM_SOURCES));
        // Any edit of the checker or of one .lcm file (its text or its name) is a new key.
        let mut edited: Vec<(&str, &str)> = LCM_SOURCES.to_vec();
        let text = format!("{} ", edited[0].1);
        edited[0].1 = &text;
        assert_ne!(hash_sources(CHECK_SOURCE, &edited), key);
        let mut renamed: Vec<(&str, &str)> = LCM_SOURCES.to_vec();
        renamed[0].0 = "other.lcm";
        assert_ne!(hash_sources(CHECK_SOURCE, &renamed), key);
        assert_ne!(hash_sources("class X {}", LCM_SOURCES), key);
    }
}
