//! Network namespaces for tests across hosts: a coordinator's host linked to
//! each worker's host by a veth pair. Needs root and iproute2 (`ip`).

use std::process::Command;

/// Network namespaces, removed (with their links) when dropped.
pub struct Hosts {
    names: Vec<String>,
}

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().unwrap_or_else(|e| {
        panic!("cannot run `ip` ({e}): this test needs iproute2 (Debian package iproute2)")
    });
    assert!(
        out.status.success(),
        "`ip {}` failed: {}; this test needs root to create network namespaces",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

impl Hosts {
    /// `coordinator` plus `workers`, worker k linked to the coordinator at
    /// 10.231.k.1 (coordinator side) / 10.231.k.2 (worker side).
    pub fn new(workers: usize) -> Hosts {
        // Tests run in parallel threads of one process: each set its own names.
        static SETS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let set = SETS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let id = (std::process::id() % 10_000) * 10 + set % 10;
        let mut names = vec![format!("leapc{id}")];
        names.extend((0..workers).map(|k| format!("leapw{k}x{id}")));
        let hosts = Hosts { names };
        for n in &hosts.names {
            ip(&["netns", "add", n]);
            ip(&["-n", n, "link", "set", "lo", "up"]);
        }
        for k in 0..workers {
            let (c_end, w_end) = (format!("lc{k}x{id}"), format!("lw{k}x{id}"));
            ip(&[
                "link", "add", &c_end, "type", "veth", "peer", "name", &w_end,
            ]);
            ip(&["link", "set", &c_end, "netns", &hosts.names[0]]);
            ip(&["link", "set", &w_end, "netns", &hosts.names[k + 1]]);
            let net = k + 1;
            ip(&[
                "-n",
                &hosts.names[0],
                "addr",
                "add",
                &format!("10.231.{net}.1/24"),
                "dev",
                &c_end,
            ]);
            ip(&[
                "-n",
                &hosts.names[k + 1],
                "addr",
                "add",
                &format!("10.231.{net}.2/24"),
                "dev",
                &w_end,
            ]);
            ip(&["-n", &hosts.names[0], "link", "set", &c_end, "up"]);
            ip(&["-n", &hosts.names[k + 1], "link", "set", &w_end, "up"]);
        }
        hosts
    }

    /// `program args` inside host `k` (0: the coordinator's).
    pub fn command(&self, k: usize, program: &str) -> Command {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &self.names[k], program]);
        cmd
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = Command::new("ip").args(["netns", "del", n]).output();
        }
    }
}
