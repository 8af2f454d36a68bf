//! `zm-robot bridge-serve`: serves a simulated robot over the bridge protocol, one client at a
//! time, so `zm-robot run --robot bridge` (or any bridge client) can be tried end to end without
//! an arm.
//!
//! Each authenticated client gets a new episode: the simulated trial restored to its start (the
//! same seed, kitchen and home pose). A stop (the client's `stop`, a refused or failed request)
//! latches for the rest of that client's connection, every later move refused with the stop's
//! reason, and is never cleared mid-connection; reconnecting starts the next episode. That is
//! a simulator's liberty: a real arm stays stopped until its operator clears it on the arm.
//!
//! Every connection authenticates, loopback included: without `--token-file` a fresh random
//! token is written to a file only this user can read. A non-loopback address needs a token
//! the operator chose (`--token-file`), and the traffic is plaintext.

use std::io::Write;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use rand::TryRngCore;
use rand::rngs::OsRng;
use zm_robot::bridge::{BridgeListener, DEFAULT_PORT, FreshEachSession, ListenEvent, ServeConfig};
use zm_robot::eval::sim_trial;
use zm_robot::kinematics::ArmModel;
use zm_robot::sim::{SimConfig, skill_from_task};

use super::common::image_size;
use super::out;

/// The robots `bridge-serve` can serve.
#[derive(Clone, Copy, ValueEnum)]
pub enum ServedRobot {
    /// The simulator: a randomized kitchen with the skill's part or object.
    Sim,
}

/// The file name of a generated token (in `$XDG_RUNTIME_DIR`, else the home directory).
const TOKEN_FILE_NAME: &str = "zm-bridge.token";

fn default_listen() -> SocketAddr {
    SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), DEFAULT_PORT)
}

/// What a client finds, for `--help`.
const SESSIONS_HELP: &str = "Each authenticated client starts a new episode: the simulated \
trial restored to its start (same seed, kitchen and home pose). A stop (a `stop` request, a \
refused or failed request, the connection ending) latches for the rest of that connection: every \
later move is refused with the stop's reason, and nothing clears it mid-connection. Reconnect \
to start over. Only a simulator may do that: a real arm stays stopped until its operator \
clears it.";

#[derive(clap::Args)]
#[command(after_help = SESSIONS_HELP)]
pub struct BridgeServeArgs {
    /// The robot to serve; `sim` is the only one for now (a real arm's driver serves itself
    /// with `zm_robot::bridge::BridgeListener` or its own implementation of the protocol).
    /// Each client gets a fresh sim; a stop latches until that client disconnects.
    #[arg(long, value_enum)]
    robot: ServedRobot,
    /// The simulated skill (slide_opening, slide_closing, hinge_opening, hinge_closing, pouring,
    /// picking, placing, cutting, stirring) or a task text ("open drawer").
    #[arg(long, default_value = "slide_opening")]
    skill: String,
    /// Built-in arm (franka_panda, widowx_250s) or an arm .json file.
    #[arg(long, default_value = "franka_panda")]
    arm: String,
    /// The simulated trial's seed (redrawn from it if the robot cannot be placed).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Simulated camera size, WIDTHxHEIGHT.
    #[arg(long, default_value = "456x256")]
    image_size: String,
    /// The address to listen on. A non-loopback address needs --token-file and carries the
    /// traffic in plaintext (no TLS): prefer an SSH tunnel to a loopback listener.
    #[arg(long, default_value_t = default_listen())]
    listen: SocketAddr,
    /// A file holding the shared token (its first line). Without it a random token is
    /// generated and written to --token-out.
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// Where a generated token is written, readable by this user only [default:
    /// $XDG_RUNTIME_DIR/zm-bridge.token, else ~/zm-bridge.token].
    #[arg(long, conflicts_with = "token_file")]
    token_out: Option<PathBuf>,
    /// The longest a client may take to send one complete request before it is disconnected
    /// (and the robot stopped), seconds.
    #[arg(long, default_value_t = 30.0)]
    idle_timeout_s: f64,
}

pub fn run(args: BridgeServeArgs) -> Result<()> {
    let BridgeServeArgs {
        robot: ServedRobot::Sim,
        skill,
        arm,
        seed,
        image_size: size,
        listen,
        token_file,
        token_out,
        idle_timeout_s,
    } = args;
    let idle_timeout = Duration::try_from_secs_f64(idle_timeout_s)
        .ok()
        .filter(|d| !d.is_zero())
        .with_context(|| format!("--idle-timeout-s {idle_timeout_s} is not a positive duration"))?;
    let remote = !listen.ip().is_loopback();
    if remote && token_file.is_none() {
        bail!(
            "--listen {listen} is not a loopback address: a remote listener needs a token you \
             chose and gave its clients, --token-file FILE (the traffic is plaintext without TLS; \
             prefer an SSH tunnel to a loopback listener)"
        );
    }
    let (token, token_path) = match &token_file {
        Some(path) => (read_token(path)?, path.clone()),
        None => {
            let path = match token_out {
                Some(path) => path,
                None => default_token_path()?,
            };
            let token = generate_token()?;
            write_private(&path, &token)?;
            (token, path)
        }
    };
    let arm = ArmModel::by_name_or_file(&arm)?;
    let config = SimConfig {
        image_size: image_size(&size)?,
        ..SimConfig::new(skill_from_task(&skill)?, arm.clone())
    };
    let (sim, used) = sim_trial(&config, seed)?;
    if used != seed {
        eprintln!("zm-robot: seed {seed} could not place the robot; trial seed {used}");
    }
    let listener = BridgeListener::bind(
        listen,
        ServeConfig {
            token,
            arm: arm.name.clone(),
            dof: arm.dof(),
            idle_timeout,
        },
    )?;
    let address = listener.local_addr();
    if remote {
        eprintln!(
            "zm-robot: warning: {address} is reachable from the network and the bridge has no \
             TLS: the token and every command travel in plaintext and can be read or replayed"
        );
    }
    out(&format!(
        "zm-robot bridge-serve: listening on {address} (sim, {}, {}, seed {used})",
        config.skill, arm.name
    ))?;
    out(&format!(
        "zm-robot bridge-serve: token file {}",
        token_path.display()
    ))?;
    if token_file.is_none() {
        eprintln!(
            "zm-robot: connect with ZM_BRIDGE_TOKEN=\"$(cat {})\" zm-robot run --robot bridge \
             --bridge {address} ...",
            token_path.display()
        );
    }
    eprintln!(
        "zm-robot: each client starts a new episode on a fresh copy of the trial; a stop \
         latches until that client disconnects"
    );
    listener.serve_sessions(&mut FreshEachSession::new(sim), |event| match event {
        ListenEvent::Served { peer, end } => eprintln!("zm-robot: {peer}: {end:?}"),
        ListenEvent::Busy { peer } => eprintln!("zm-robot: {peer}: turned away, busy"),
        ListenEvent::AcceptFailed(e) => eprintln!("zm-robot: accept failed: {e}"),
    });
    Ok(())
}

/// The token in `path`: its first line, trimmed. Warns when others can read the file.
fn read_token(path: &Path) -> Result<String> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the token file {}", path.display()))?;
    let token = text.lines().next().unwrap_or("").trim().to_string();
    if token.is_empty() {
        bail!("the token file {} is empty", path.display());
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path)?.permissions().mode();
        if mode & 0o077 != 0 {
            eprintln!(
                "zm-robot: warning: the token file {} can be read by other users (mode {:o}); \
                 chmod 600 it",
                path.display(),
                mode & 0o777
            );
        }
    }
    Ok(token)
}

/// 32 bytes from the operating system's generator, hex-encoded.
fn generate_token() -> Result<String> {
    let mut bytes = [0u8; 32];
    OsRng
        .try_fill_bytes(&mut bytes)
        .context("the operating system's random generator failed")?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// `$XDG_RUNTIME_DIR/zm-bridge.token` (a per-user directory others cannot enter), else the
/// home directory.
fn default_token_path() -> Result<PathBuf> {
    let dir = std::env::var_os("XDG_RUNTIME_DIR")
        .filter(|d| !d.is_empty())
        .or_else(|| std::env::var_os("HOME").filter(|d| !d.is_empty()))
        .context("neither $XDG_RUNTIME_DIR nor $HOME is set: pass --token-out FILE")?;
    Ok(PathBuf::from(dir).join(TOKEN_FILE_NAME))
}

/// Writes `token` to `path` atomically (a new file beside it, renamed over it), readable and
/// writable by this user only, so a client never reads half a token and no one else reads it.
fn write_private(path: &Path, token: &str) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .with_context(|| format!("--token-out {} names no file", path.display()))?;
    let temp = dir.join(format!(
        ".{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    let mut options = std::fs::OpenOptions::new();
    // `create_new` never follows a planted link or reuses someone else's file.
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    let written = options
        .open(&temp)
        .and_then(|mut file| {
            file.write_all(format!("{token}\n").as_bytes())?;
            file.sync_all()
        })
        .and_then(|()| std::fs::rename(&temp, path));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&temp);
        return Err(e).with_context(|| format!("cannot write the token file {}", path.display()));
    }
    Ok(())
}
