//! `ftc-gateway`: the FE/FTC gateway's command line.
//!
//! Commands: `plants` (list the built-in plants), `simulate` (run a scenario in-process and
//! write a recording and a plot). Errors print their whole cause chain; bad configuration
//! exits with code 2, other failures with 1.

use anyhow::Result;
use clap::{Parser, Subcommand};
use ftc_gateway::app;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "ftc-gateway",
    version,
    about = "Model-based fault estimation and fault-tolerant control gateway for HIL testing"
)]
struct Cli {
    /// Log filter (tracing env-filter syntax), e.g. `info` or `ftc_gateway=debug`.
    #[arg(long, global = true, default_value = "warn", env = "FTC_LOG")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the built-in plants with their signals, units and limits.
    Plants {
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Run a scenario with a controller in the loop; write a CSV recording and an SVG plot.
    Simulate {
        /// Scenario file (TOML). Without it, the embedded default: wind-turbine benchmark
        /// fault 7 with the baseline controller.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// CSV output path (default `runs/<scenario>.csv`); the plot goes beside it as .svg.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
        /// Do not write the plot.
        #[arg(long)]
        no_plot: bool,
        /// Record every n-th control period (overrides the scenario's record_every).
        #[arg(long)]
        record_every: Option<u32>,
    },
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Plants { json } => {
            let list = app::plants_cmd::listing();
            if json {
                println!("{}", serde_json::to_string_pretty(&list)?);
            } else {
                print!("{}", app::plants_cmd::render(&list));
            }
        }
        Command::Simulate {
            scenario,
            out,
            json,
            no_plot,
            record_every,
        } => {
            let opts = app::simulate::SimulateOptions {
                scenario,
                out,
                no_plot,
                record_every,
                progress: !json && std::io::IsTerminal::is_terminal(&std::io::stderr()),
            };
            let (report, _) = app::simulate::simulate(&opts)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", app::simulate::render(&report));
            }
        }
    }
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_new(&cli.log).unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        let config = e
            .chain()
            .any(|c| c.downcast_ref::<plants::error::ConfigError>().is_some());
        std::process::exit(if config { 2 } else { 1 });
    }
}
