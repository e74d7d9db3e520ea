//! The one rule for whether a committed job's files still hold, used
//! wherever a build decides that a job need not run again: a resumed
//! `submit` (its journal), a restarted service (its store), a training step,
//! and a service reusing an earlier version's output.

use std::path::Path;

use leap_dataset::shard::sha256_hex;
use leap_protocol::messages::JobReport;

/// Whether every file `report` vouches for is in `dir` as a plain file with
/// its SHA-256: the job's output (at `output`, also of the size recorded)
/// and a train or eval job's other files.
pub fn intact(dir: &Path, output: &str, report: &JobReport) -> bool {
    let output_size = report.expected_output().and_then(|(_, size)| size);
    report.written(output).iter().all(|(path, sha)| {
        let path_in_dir = dir.join(path);
        let Ok(meta) = std::fs::symlink_metadata(&path_in_dir) else {
            return false;
        };
        // The size first: a truncated shard is told without reading it.
        let size_differs = path == output && output_size.is_some_and(|s| s != meta.len());
        meta.is_file()
            && !size_differs
            && std::fs::read(&path_in_dir).is_ok_and(|b| sha256_hex(&b) == *sha)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use leap_common::jobs::JobId;
    use leap_protocol::messages::FileReport;

    fn report_of(files: &[(&str, &[u8])]) -> JobReport {
        let mut r = JobReport::empty(&JobId("j".into()));
        r.files = files.iter().map(|(p, b)| FileReport::of(p, b)).collect();
        r
    }

    #[test]
    fn every_file_must_hold_its_bytes() {
        let dir = tempfile::tempdir().expect("temp dir");
        let d = dir.path();
        std::fs::write(d.join("out.bin"), b"output").expect("write");
        std::fs::write(d.join("extra.bin"), b"extra").expect("write");
        let report = report_of(&[("out.bin", b"output"), ("extra.bin", b"extra")]);
        assert!(intact(d, "out.bin", &report));
        // A job without an output file vouches for nothing.
        assert!(intact(d, "none", &JobReport::empty(&JobId("n".into()))));

        std::fs::write(d.join("extra.bin"), b"EXTRA").expect("write");
        assert!(!intact(d, "out.bin", &report), "a changed extra file");
        std::fs::write(d.join("extra.bin"), b"extra").expect("write");
        std::fs::write(d.join("out.bin"), b"outp").expect("write");
        assert!(!intact(d, "out.bin", &report), "a truncated output");
        std::fs::remove_file(d.join("out.bin")).expect("rm");
        assert!(!intact(d, "out.bin", &report), "a missing output");
        std::fs::create_dir(d.join("out.bin")).expect("mkdir");
        assert!(!intact(d, "out.bin", &report), "a folder in its place");
    }
}
