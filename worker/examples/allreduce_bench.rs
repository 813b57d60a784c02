//! Runs the all-reduce benchmark before the `momad bench allreduce` CLI exists, using this
//! example as the rank executable (it routes the hidden `__allreduce-bench-rank` argument to
//! `bench_rank_main`, exactly as the `momad` binary does). Prints one JSON object per size.
//!
//! ```text
//! cargo run --release -p momad-worker --example allreduce_bench -- [--world-size N] [--warmup W] [--iters N] [--spin-us S] [BYTES...]
//! ```

use std::process::ExitCode;

use momad_worker::collective::bench::{
    AllReduceBenchOptions, RANK_SUBCOMMAND, bench_rank_main, run_allreduce_bench,
};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some(RANK_SUBCOMMAND) {
        return bench_rank_main(&args[1..]);
    }
    let mut opts = AllReduceBenchOptions::default();
    let mut sizes = Vec::new();
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        let mut number = |name: &str| -> Result<usize, String> {
            it.next()
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| format!("{name} needs a number"))
        };
        let parsed = match arg.as_str() {
            "--world-size" => number("--world-size").map(|v| opts.world_size = v),
            "--warmup" => number("--warmup").map(|v| opts.warmup = v),
            "--iters" => number("--iters").map(|v| opts.iterations = v),
            "--spin-us" => number("--spin-us").map(|v| opts.spin = std::time::Duration::from_micros(v as u64)),
            other => other
                .parse()
                .map(|v| sizes.push(v))
                .map_err(|_| format!("unexpected argument {other:?}")),
        };
        if let Err(msg) = parsed {
            eprintln!("allreduce_bench: {msg}");
            return ExitCode::from(2);
        }
    }
    if !sizes.is_empty() {
        opts.sizes = sizes;
    }
    let exe = match std::env::current_exe() {
        Ok(exe) => exe,
        Err(err) => {
            eprintln!("allreduce_bench: cannot locate this executable: {err}");
            return ExitCode::from(1);
        }
    };
    match run_allreduce_bench(&exe, &opts) {
        Ok(records) => {
            for record in records {
                match serde_json::to_string(&record) {
                    Ok(line) => println!("{line}"),
                    Err(err) => eprintln!("allreduce_bench: {err}"),
                }
            }
            ExitCode::SUCCESS
        }
        Err(err) => {
            eprintln!("allreduce_bench: {err}");
            ExitCode::from(1)
        }
    }
}
