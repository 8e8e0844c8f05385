//! Process and CPU accounting from /proc: the machine's busy and stolen
//! time, one process's CPU, the PostgreSQL server's processes, and waiting
//! for a quiet machine.

use std::collections::HashMap;
use std::process::Command;
use std::time::{Duration, Instant};

/// The cores this process may use.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = cores();
    format!("{cores} cores, {cpu}")
}

/// Clock ticks per second of /proc's CPU times (`getconf CLK_TCK`; Linux: 100).
pub fn clk_tck() -> f64 {
    Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8_lossy(&o.stdout).trim().parse().ok())
        .unwrap_or(100.0)
}

/// The machine's CPU time so far (/proc/stat, ticks): (busy, all, steal).
pub fn machine_cpu() -> (f64, f64, f64) {
    let text = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let v: Vec<f64> = text
        .lines()
        .next()
        .unwrap_or("")
        .split_whitespace()
        .skip(1)
        .filter_map(|x| x.parse().ok())
        .collect();
    if v.len() < 8 {
        return (0.0, 0.0, 0.0);
    }
    // user nice system idle iowait irq softirq steal
    let (idle, steal) = (v[3] + v[4], v[7]);
    let all: f64 = v[..8].iter().sum();
    (all - idle - steal, all, steal)
}

/// Cores busy over the next `window` (others' load when we run nothing).
pub fn busy_cores(window: Duration) -> f64 {
    let (b0, a0, _) = machine_cpu();
    std::thread::sleep(window);
    let (b1, a1, _) = machine_cpu();
    let cores = cores() as f64;
    if a1 > a0 {
        (b1 - b0) / (a1 - a0) * cores
    } else {
        f64::NAN
    }
}

/// Waits up to `max_s` for a half second in which under 0.25 cores are busy
/// (a shared machine: other tenants' builds); returns the last load seen.
pub fn wait_quiet(max_s: f64) -> f64 {
    let deadline = Instant::now() + Duration::from_secs_f64(max_s);
    loop {
        let busy = busy_cores(Duration::from_millis(500));
        if busy < 0.25 || Instant::now() >= deadline {
            return busy;
        }
    }
}

/// utime + stime of a process (ticks); 0 if it is gone.
pub fn process_cpu(pid: u32) -> f64 {
    let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return 0.0;
    };
    // the fields after the parenthesised command name
    let rest = text.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let get = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    get(11) + get(12)
}

/// CPU ticks, by pid, of the PostgreSQL server listening on `port` (its
/// postmaster, found by the `port=` of its command line as `.ci/postgres`
/// starts it, and the postmaster's children: backends, checkpointer, WAL
/// writer). Empty if no such process is on this machine.
pub fn postgres_cpu(port: u16) -> HashMap<u32, f64> {
    let mut procs = Vec::new(); // (pid, ppid, cmdline)
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        if !std::fs::read_to_string(format!("/proc/{pid}/comm")).is_ok_and(|c| c.trim() == "postgres") {
            continue;
        }
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        let ppid = stat
            .rsplit(')')
            .next()
            .and_then(|r| r.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok())
            .unwrap_or(0);
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        procs.push((pid, ppid, String::from_utf8_lossy(&cmdline).replace('\0', " ")));
    }
    let needle = format!("port={port} ");
    let Some(master) = procs
        .iter()
        .find(|(_, _, cmd)| format!("{cmd} ").contains(&needle))
        .map(|p| p.0)
    else {
        return Default::default();
    };
    procs
        .iter()
        .filter(|(pid, ppid, _)| *pid == master || *ppid == master)
        .map(|&(pid, _, _)| (pid, process_cpu(pid)))
        .collect()
}

/// CPU ticks the `postgres` processes used between two snapshots (a
/// process that ended in between is not counted).
pub fn postgres_delta(before: &HashMap<u32, f64>, after: &HashMap<u32, f64>) -> f64 {
    after
        .iter()
        .map(|(pid, t)| t - before.get(pid).copied().unwrap_or(0.0))
        .sum()
}
