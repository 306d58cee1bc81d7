//! Names of the recordings a batch command is given: `NAME=PATH` names one explicitly; otherwise the name
//! is the folder or file stem, with as many parent folders as it takes to be meaningful and unique
//! (`walking-cat/OBJ`, not `OBJ`; `a/take` and `b/take`, not `take` twice). Two recordings that would
//! still share a name are an error that names both paths.
//!
//! Looks at the file system only to tell folders from files (a file's name loses its extension) and to
//! let an existing path that contains `=` win over the `NAME=PATH` reading. It does not read recordings.

use std::path::{Component, Path, PathBuf};

/// Last path parts that say nothing about the motion: a name ending in one of them takes its parent too.
pub const GENERIC_PARTS: &[&str] = &[
    "obj",
    "ply",
    "pc2",
    "mesh",
    "meshes",
    "frames",
    "frame",
    "data",
    "seq",
    "sequence",
    "sequences",
    "out",
    "output",
    "export",
    "exports",
    "cache",
    "anim",
    "animation",
    "recording",
];

/// A recording with the name it goes by.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NamedPath {
    /// The reference name.
    pub name: String,
    /// The recording, as given.
    pub path: PathBuf,
}

/// Why names could not be given.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// Two recordings would have one name.
    #[error(
        "two references would both be called {name:?}: {} and {}; name them with NAME=PATH (e.g. {}-2={})",
        first.display(),
        second.display(),
        name.rsplit('/').next().unwrap_or(name),
        second.display()
    )]
    Duplicate {
        /// The shared name.
        name: String,
        /// The first recording.
        first: PathBuf,
        /// The second.
        second: PathBuf,
    },
    /// `=PATH` or a name with characters a name cannot have.
    #[error("{arg:?}: a reference name must be non-empty and must not contain '/' or ','; write NAME=PATH")]
    BadName {
        /// The argument as given.
        arg: String,
    },
}

/// One argument, `PATH` or `NAME=PATH`: the explicit name (if any) and the path. A path that exists wins
/// over the `NAME=PATH` reading, so files with `=` in their name still work.
pub fn parse_arg(arg: &str) -> Result<(Option<String>, PathBuf), NameError> {
    if Path::new(arg).exists() {
        return Ok((None, PathBuf::from(arg)));
    }
    match arg.split_once('=') {
        Some((name, path)) if !path.is_empty() => {
            if name.is_empty() || name.contains('/') || name.contains(',') {
                return Err(NameError::BadName { arg: arg.to_string() });
            }
            Ok((Some(name.to_string()), PathBuf::from(path)))
        }
        _ => Ok((None, PathBuf::from(arg))),
    }
}

/// The parts of `path` a name is made of, last first: the file stem (or folder name), then its parents.
/// Relative paths are taken against the working directory, so that `.` and `..` have names.
fn name_parts(path: &Path) -> Vec<String> {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut parts: Vec<String> = Vec::new();
    for c in absolute.components() {
        match c {
            Component::Normal(s) => parts.push(s.to_string_lossy().into_owned()),
            Component::ParentDir => {
                parts.pop();
            }
            _ => {}
        }
    }
    if !path.is_dir()
        && let Some(last) = parts.last_mut()
    {
        // `FILE.gltf#ANIMATION` names one animation of a file: keep the animation in the name.
        let (file, animation) = match last.split_once('#') {
            Some((f, a)) => (f.to_string(), Some(a.to_string())),
            None => (last.clone(), None),
        };
        let stem = Path::new(&file).file_stem().map_or(file.clone(), |s| s.to_string_lossy().into_owned());
        *last = match animation {
            Some(a) => format!("{stem}#{a}"),
            None => stem,
        };
    }
    parts.reverse();
    if parts.is_empty() {
        parts.push(path.display().to_string());
    }
    parts
}

fn is_generic(part: &str) -> bool {
    GENERIC_PARTS.iter().any(|g| g.eq_ignore_ascii_case(part))
}

/// The name made of the last `depth` parts.
fn joined(parts: &[String], depth: usize) -> String {
    let mut v: Vec<&str> = parts[..depth.min(parts.len())].iter().map(String::as_str).collect();
    v.reverse();
    v.join("/")
}

/// Names every argument (`PATH` or `NAME=PATH`, see [`parse_arg`]); see the module doc for the rule.
pub fn resolve(args: &[String]) -> Result<Vec<NamedPath>, NameError> {
    let parsed: Vec<(Option<String>, PathBuf)> = args.iter().map(|a| parse_arg(a)).collect::<Result<_, _>>()?;
    resolve_parsed(&parsed)
}

/// As [`resolve`], for paths without explicit names.
pub fn resolve_paths(paths: &[PathBuf]) -> Result<Vec<NamedPath>, NameError> {
    let parsed: Vec<(Option<String>, PathBuf)> = paths.iter().map(|p| (None, p.clone())).collect();
    resolve_parsed(&parsed)
}

fn resolve_parsed(parsed: &[(Option<String>, PathBuf)]) -> Result<Vec<NamedPath>, NameError> {
    let parts: Vec<Vec<String>> = parsed.iter().map(|(_, p)| name_parts(p)).collect();
    // Depth per default name: one part, two when the last says nothing; explicit names have none.
    let mut depth: Vec<usize> = parts
        .iter()
        .zip(parsed)
        .map(|(ps, (name, _))| match name {
            Some(_) => 0,
            None if ps.len() > 1 && is_generic(&ps[0]) => 2,
            None => 1,
        })
        .collect();
    let name_of = |i: usize, depth: &[usize]| -> String {
        match &parsed[i].0 {
            Some(n) => n.clone(),
            None => joined(&parts[i], depth[i]),
        }
    };
    loop {
        let names: Vec<String> = (0..parsed.len()).map(|i| name_of(i, &depth)).collect();
        let mut grew = false;
        for i in 0..names.len() {
            let shared = names.iter().enumerate().any(|(j, n)| j != i && *n == names[i]);
            if shared && depth[i] > 0 && depth[i] < parts[i].len() {
                depth[i] += 1;
                grew = true;
            }
        }
        if !grew {
            break;
        }
    }
    let named: Vec<NamedPath> =
        (0..parsed.len()).map(|i| NamedPath { name: name_of(i, &depth), path: parsed[i].1.clone() }).collect();
    for (i, a) in named.iter().enumerate() {
        if let Some(b) = named[i + 1..].iter().find(|b| b.name == a.name) {
            return Err(NameError::Duplicate { name: a.name.clone(), first: a.path.clone(), second: b.path.clone() });
        }
    }
    Ok(named)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(args: &[&str]) -> Result<Vec<String>, NameError> {
        let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        Ok(resolve(&args)?.into_iter().map(|n| n.name).collect())
    }

    #[test]
    fn a_generic_last_part_takes_its_parent() {
        assert_eq!(names(&["/data/walking-cat/OBJ"]).unwrap(), ["walking-cat/OBJ"]);
        assert_eq!(names(&["/data/horse-gallop"]).unwrap(), ["horse-gallop"]);
        assert_eq!(names(&["/data/walk/run_1.pc2"]).unwrap(), ["run_1"]);
        assert_eq!(names(&["/d/Fox.gltf#Walk", "/d/Fox.gltf#Run"]).unwrap(), ["Fox#Walk", "Fox#Run"]);
    }

    #[test]
    fn repeated_names_grow_until_unique() {
        assert_eq!(names(&["/x/a/take", "/x/b/take", "/x/c"]).unwrap(), ["a/take", "b/take", "c"]);
        assert_eq!(names(&["/p/a/z/take", "/q/a/z/take"]).unwrap(), ["p/a/z/take", "q/a/z/take"]);
    }

    #[test]
    fn explicit_names_win_and_defaults_move_away_from_them() {
        assert_eq!(names(&["gallop=/d/h/g", "/d/other"]).unwrap(), ["gallop", "other"]);
        assert_eq!(names(&["take=/d/h/g", "/d/a/take"]).unwrap(), ["take", "a/take"]);
    }

    #[test]
    fn a_name_collision_is_refused_with_both_paths() {
        let e = names(&["/d/a/take", "/d/a/take"]).unwrap_err();
        let text = e.to_string();
        assert!(text.contains("/d/a/take and /d/a/take"), "{text}");
        let e = names(&["x=/d/one", "x=/d/two"]).unwrap_err();
        assert_eq!(e, NameError::Duplicate { name: "x".into(), first: "/d/one".into(), second: "/d/two".into() });
        assert!(matches!(names(&["=/d/one"]), Err(NameError::BadName { .. })));
    }
}
