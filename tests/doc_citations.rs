//! Every citation of a design document points inside the repository, at a page and section
//! that exist.
//!
//! The design lives in `docs/` (docs/README.md lists it). A comment, test, config or README
//! line that cites a design page must name it as `docs/<page>.md` (optionally
//! `docs/<page>.md#<section>`, a GitHub heading anchor); pages inside `docs/` link each other
//! relatively (by file name and anchor). Refused, with `path:line`:
//! - a bare page name outside `docs/` (the file name without its folder) or under another
//!   folder;
//! - a path into the design's old home outside the repository (the `spec` folder, the thesis
//!   text file): cite `docs/` and the public thesis by section instead;
//! - a cited page that does not exist under `docs/`, or a `#section` that is none of its
//!   headings.
//!
//! The files checked are the repository's files as git sees them (tracked, and new ones not
//! ignored; without git, the tree minus build output); files that are not UTF-8 (images) are
//! skipped. The needles below are
//! assembled at run time so this file does not cite anything itself.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use dualarm_stack::run::repo_root;

/// The design pages the code has always cited by bare name.
const DESIGN_PAGES: [&str; 7] = [
    "architecture",
    "nfppc",
    "scenarios",
    "kinematics",
    "arm-io-can",
    "lcm",
    "formats",
];

/// A character that continues a path or a name (so it is not a boundary before a page name).
fn is_name_char(c: char) -> bool {
    c.is_alphanumeric() || matches!(c, '_' | '-' | '.' | '/')
}

/// GitHub's anchor of a heading: lower case, punctuation dropped (letters, digits, `-`, `_` and
/// spaces kept), spaces to `-`.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || matches!(c, ' ' | '-' | '_'))
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The anchors of a markdown page's headings (outside code fences), with GitHub's `-1`, `-2`
/// suffixes for repeats.
fn anchors(markdown: &str) -> BTreeSet<String> {
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut out = BTreeSet::new();
    let mut fenced = false;
    for line in markdown.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        // An explicit anchor (`<a id="name"></a>`, for a bullet that is cited).
        let mut rest = line;
        while let Some(at) = rest.find("<a id=\"") {
            rest = &rest[at + 7..];
            if let Some(end) = rest.find('"') {
                out.insert(rest[..end].to_string());
            }
        }
        let hashes = line.chars().take_while(|&c| c == '#').count();
        if !(1..=6).contains(&hashes) || !line[hashes..].starts_with(' ') {
            continue;
        }
        let base = slug(&line[hashes..]);
        let n = seen.entry(base.clone()).or_insert(0);
        out.insert(if *n == 0 {
            base.clone()
        } else {
            format!("{base}-{n}")
        });
        *n += 1;
    }
    out
}

/// The design pages: `docs/<name>.md` → the page's text.
type Pages = BTreeMap<String, String>;

/// Reads a page reference starting at byte `at` of `line` (`name.md` then an optional
/// `#anchor`): (file name, anchor, end).
fn page_ref(line: &str, at: usize) -> Option<(&str, Option<&str>, usize)> {
    let rest = &line[at..];
    let name_len = rest
        .find(|c: char| !(c.is_alphanumeric() || matches!(c, '_' | '-' | '.')))
        .unwrap_or(rest.len());
    let name = rest[..name_len]
        .strip_suffix('.')
        .unwrap_or(&rest[..name_len]);
    if !name.ends_with(".md") || name.len() <= 3 {
        return None;
    }
    let mut end = at + name.len();
    let anchor = line[end..].strip_prefix('#').map(|a| {
        let len = a
            .find(|c: char| !(c.is_alphanumeric() || matches!(c, '_' | '-')))
            .unwrap_or(a.len());
        end += 1 + len;
        &a[..len]
    });
    Some((name, anchor.filter(|a| !a.is_empty()), end))
}

/// Checks one reference to page `docs/<file>` (with its anchor) against `pages`.
fn check_ref(pages: &Pages, file: &str, anchor: Option<&str>) -> Option<String> {
    let key = format!("docs/{file}");
    let Some(text) = pages.get(&key) else {
        return Some(format!("cites `{key}`, which does not exist"));
    };
    let anchor = anchor?;
    if anchors(text).contains(anchor) {
        None
    } else {
        Some(format!(
            "cites `{key}#{anchor}`, but `{key}` has no heading with that anchor"
        ))
    }
}

/// Every violation in `text`, the content of repository file `path`, as `path:line: message`.
fn check_file(path: &str, text: &str, pages: &Pages) -> Vec<String> {
    let docs_dir = ["do", "cs/"].concat();
    let in_docs = path.starts_with(&docs_dir);
    let spec_dir = ["sp", "ec/"].concat();
    let thesis_text = ["thesis", ".txt"].concat();
    let mut found = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut report = |message: String| found.push(format!("{path}:{}: {message}", n + 1));

        for (at, _) in line.match_indices(&spec_dir) {
            let before = line[..at].chars().next_back();
            if before.is_none_or(|c| !(c.is_alphanumeric() || c == '_')) {
                report(format!(
                    "cites `{}`, a design folder outside the repository: cite docs/ instead",
                    &line[at..]
                        .split(|c: char| c.is_whitespace() || c == '`')
                        .next()
                        .unwrap_or("")
                ));
            }
        }
        if line.contains(&thesis_text) {
            report(format!(
                "cites `{thesis_text}`, a file outside the repository: cite the public thesis by \
                 section (docs/architecture.md says which thesis)"
            ));
        }

        // `docs/<file>.md[#anchor]` anywhere.
        let mut docs_refs = BTreeSet::new();
        for (at, _) in line.match_indices(&docs_dir) {
            if let Some((file, anchor, _)) = page_ref(line, at + docs_dir.len()) {
                docs_refs.insert(at + docs_dir.len());
                if let Some(m) = check_ref(pages, file, anchor) {
                    report(m);
                }
            }
        }

        // Bare page names: relative links inside docs/, refused elsewhere.
        for page in DESIGN_PAGES {
            let needle = format!("{page}.md");
            for (at, _) in line.match_indices(&needle) {
                if docs_refs.contains(&at) {
                    continue;
                }
                let before = line[..at].chars().next_back();
                if before.is_some_and(|c| is_name_char(c) && c != '/') {
                    continue; // part of a longer name (`my-nfppc.md`)
                }
                let (file, anchor, _) = page_ref(line, at).expect("the needle is a page name");
                if in_docs && before != Some('/') {
                    if let Some(m) = check_ref(pages, file, anchor) {
                        report(m);
                    }
                } else {
                    report(format!(
                        "cites `{}` without its folder: write `{docs_dir}{file}` (the path in the \
                         repository)",
                        &line[at..at + file.len()]
                    ));
                }
            }
        }

        // Inside docs/: other relative page links and same-page anchors.
        if in_docs {
            for (at, _) in line.match_indices("](") {
                let target = &line[at + 2..];
                if let Some(anchor) = target.strip_prefix('#') {
                    let len = anchor
                        .find(|c: char| !(c.is_alphanumeric() || matches!(c, '_' | '-')))
                        .unwrap_or(anchor.len());
                    let file = &path[docs_dir.len()..];
                    if let Some(m) = check_ref(pages, file, Some(&anchor[..len])) {
                        report(m);
                    }
                } else if let Some((file, anchor, _)) = page_ref(line, at + 2)
                    && !DESIGN_PAGES.iter().any(|p| file == format!("{p}.md"))
                    && let Some(m) = check_ref(pages, file, anchor)
                {
                    report(m);
                }
            }
        }
    }
    found
}

/// Checks every file; `files` are (path relative to the repository, text).
fn check_all(files: &[(String, String)]) -> Vec<String> {
    let docs_dir = ["do", "cs/"].concat();
    let pages: Pages = files
        .iter()
        .filter(|(p, _)| {
            p.strip_prefix(&docs_dir)
                .is_some_and(|f| f.ends_with(".md") && !f.contains('/'))
        })
        .cloned()
        .collect();
    files
        .iter()
        .flat_map(|(path, text)| check_file(path, text, &pages))
        .collect()
}

/// The repository's files: tracked and new unignored ones when git knows them, else the tree
/// without build output and hidden folders other than `.ci` and `.config`.
fn repository_files(root: &Path) -> Vec<PathBuf> {
    let git = std::process::Command::new("git")
        .arg("-C")
        .arg(root)
        .args([
            "ls-files",
            "-z",
            "--cached",
            "--others",
            "--exclude-standard",
        ])
        .output();
    if let Ok(out) = git
        && out.status.success()
        && !out.stdout.is_empty()
    {
        return out
            .stdout
            .split(|&b| b == 0)
            .filter(|p| !p.is_empty())
            .map(|p| PathBuf::from(String::from_utf8_lossy(p).into_owned()))
            .collect();
    }
    let mut out = Vec::new();
    let mut dirs = vec![PathBuf::new()];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(root.join(&dir)).expect("readable tree") {
            let entry = entry.expect("readable entry");
            let name = entry.file_name().to_string_lossy().into_owned();
            let rel = dir.join(&name);
            if entry.file_type().expect("file type").is_dir() {
                let skip = matches!(name.as_str(), "target" | "runs" | "run-plots" | ".git")
                    || (name.starts_with('.') && !matches!(name.as_str(), ".ci" | ".config"));
                if !skip {
                    dirs.push(rel);
                }
            } else {
                out.push(rel);
            }
        }
    }
    out
}

#[test]
fn every_design_citation_names_a_page_and_section_under_docs() {
    let root = repo_root();
    let files: Vec<(String, String)> = repository_files(&root)
        .into_iter()
        .filter_map(|rel| {
            let bytes = std::fs::read(root.join(&rel)).ok()?;
            let text = String::from_utf8(bytes).ok()?;
            Some((rel.to_string_lossy().replace('\\', "/"), text))
        })
        .collect();
    assert!(
        files.iter().any(|(p, _)| p == "docs/architecture.md"),
        "the design pages are missing from the files checked"
    );
    let problems = check_all(&files);
    assert!(
        problems.is_empty(),
        "{} citation problem(s):\n{}",
        problems.len(),
        problems.join("\n")
    );
}

/// A page's file name, assembled so that this file cites nothing by bare name.
fn md(page: &str) -> String {
    format!("{page}.md")
}

/// The design pages of the checks below: two pages with a few headings.
fn fixture_pages(extra: &[(&str, &str)]) -> Vec<(String, String)> {
    let docs = ["do", "cs/"].concat();
    let (nf, arch) = (md("nfppc"), md("architecture"));
    let mut files = vec![
        (
            format!("{docs}{nf}"),
            "# NF-PPC\n## Numerics\n### Stiffness\n```\n## Not a heading\n```\n## Guards\n## Guards\n"
                .to_string(),
        ),
        (
            format!("{docs}{arch}"),
            format!("# Architecture\n## Time and clocks\nSee [the law]({nf}#guards).\n"),
        ),
    ];
    files.extend(extra.iter().map(|(p, t)| (p.to_string(), t.to_string())));
    files
}

#[test]
fn anchors_follow_github() {
    assert!(anchors("- <a id=\"one-bus\"></a>**One bus.** text").contains("one-bus"));
    assert_eq!(slug(" Time and clocks"), "time-and-clocks");
    assert_eq!(slug("dumbo-exp2"), "dumbo-exp2");
    assert_eq!(slug("`<ARM>_STATUS` (e.g. x)"), "arm_status-eg-x");
    assert_eq!(
        slug("NF-PPC: the planner's mathematics"),
        "nf-ppc-the-planners-mathematics"
    );
    let a = anchors("# A\n## B c\n```\n# Fenced\n```\n## B c\n#not\n");
    assert_eq!(
        a,
        ["a", "b-c", "b-c-1"]
            .into_iter()
            .map(String::from)
            .collect()
    );
}

#[test]
fn good_citations_pass() {
    let docs = ["do", "cs/"].concat();
    let (nf, arch) = (md("nfppc"), md("architecture"));
    let files = fixture_pages(&[
        (
            "crates/math/src/x.rs",
            &format!("// See {docs}{nf}#stiffness and {docs}{arch}.\n"),
        ),
        (
            "config/a.ron",
            &format!("// Format: {docs}{nf}#guards-1, ../{docs}{nf}\n"),
        ),
        (
            "README.md",
            &format!("a crates/cli/README.md link, my-{nf}, the spec's table\n"),
        ),
    ]);
    assert_eq!(check_all(&files), Vec::<String>::new());
}

#[test]
fn a_citation_outside_the_repository_fails() {
    let spec = ["sp", "ec/"].concat();
    let cases = [
        format!("// see {spec}{}", md("nfppc")),
        format!("// see shared/{spec}{} \"Time\"", md("architecture")),
        format!("// the design lives in shared/{spec} for now"),
        format!("// ../seed/{}", ["thesis", ".txt"].concat()),
        format!("// see {} \"Stiffness\"", md("nfppc")),
        format!("// the format of {}", md("lcm")),
    ];
    for case in cases {
        let files = fixture_pages(&[("src/a.rs", &case)]);
        let problems = check_all(&files);
        assert!(
            !problems.is_empty() && problems.iter().all(|p| p.starts_with("src/a.rs:1: ")),
            "{case}: {problems:?}"
        );
    }
}

#[test]
fn a_missing_page_or_section_fails() {
    let docs = ["do", "cs/"].concat();
    let (nf, arch) = (md("nfppc"), md("architecture"));
    let cases = [
        format!("// {docs}{}", md("missing")),
        format!("// {docs}{nf}#not-a-heading"),
        format!("// {docs}{nf}#stifness"),
        format!("// {docs}{arch}#time-and-clocks-1"),
    ];
    for case in cases {
        let files = fixture_pages(&[("tests/t.rs", &case)]);
        let problems = check_all(&files);
        assert_eq!(problems.len(), 1, "{case}: {problems:?}");
    }
    // Inside docs/, relative links are checked the same way.
    let files = fixture_pages(&[(
        &format!("{docs}{}", md("formats")),
        &format!(
            "# Formats\n[a]({nf}#nope), [b]({}), [c](#formats), [d](#gone)\n",
            md("missing")
        ),
    )]);
    let problems = check_all(&files);
    assert_eq!(problems.len(), 3, "{problems:?}");
}
