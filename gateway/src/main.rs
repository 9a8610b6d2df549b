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
    /// Design observer and controller gains for a plant with an FE/FTC strategy.
    Design {
        /// Built-in plant name (see `plants`) or a plant file.
        #[arg(long)]
        plant: String,
        /// Strategy: nominal, separated, sequential, iterative.
        #[arg(long)]
        strategy: String,
        /// Design options (TOML).
        #[arg(long)]
        options: Option<PathBuf>,
        /// Gains output (.toml or .json; default gains/<plant>-<strategy>.toml).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
        /// Write every LMI problem in the neutral JSON form into this directory (before
        /// solving), for outside solvers.
        #[arg(long)]
        export_dir: Option<PathBuf>,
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
        /// Design this FE/FTC strategy for the scenario's plant at start-up and run it
        /// (nominal, separated, sequential, iterative).
        #[arg(long)]
        strategy: Option<String>,
        /// Run the FE/FTC loop from a gains file written by `design`.
        #[arg(long)]
        gains: Option<PathBuf>,
        /// Design options for --strategy (TOML).
        #[arg(long)]
        options: Option<PathBuf>,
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
        Command::Design {
            plant,
            strategy,
            options,
            out,
            json,
            export_dir,
        } => {
            let args = app::design_cmd::DesignArgs {
                plant,
                strategy,
                options,
                out,
                export_dir,
            };
            let (d, path) = app::design_cmd::run(&args)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&d.report)?);
            } else {
                print!("{}", app::design_cmd::render(&d, &path));
            }
        }
        Command::Simulate {
            scenario,
            out,
            json,
            no_plot,
            record_every,
            strategy,
            gains,
            options,
        } => {
            let opts = app::simulate::SimulateOptions {
                scenario,
                out,
                no_plot,
                record_every,
                strategy,
                gains,
                options,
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
