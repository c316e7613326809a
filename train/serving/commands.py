"""``fgeqa serve``: the compact model behind openpi's websocket policy protocol."""
from __future__ import annotations

import argparse

SERVE_HELP = """\
Serve a `fgeqa train` checkpoint over openpi's websocket policy protocol, so that it can run on
a GPU machine while the simulator runs elsewhere:

  fgeqa serve runs/train-stage2 --port 8000
  fgeqa eval runs/default --policy compact=ws://127.0.0.1:8000 --out runs/eval-remote

On connect it sends its metadata; each request is an observation (fpv, initial, state,
initial_state, prompt, seed, step), each reply an (H, 7) action chunk; a stage-2 checkpoint
also answers in a second request. The keys and the action layout: train/serving/protocol.py
and the README's "Your policy in the loop". openpi's own client works too:
openpi_client.websocket_client_policy.WebsocketClientPolicy(host, port, api_key).

It binds 127.0.0.1 unless --host says otherwise; with --api-key-env VAR, clients must send the
key in $VAR as the header 'Authorization: Api-Key KEY' (fgeqa eval reads it from
$FGEQA_POLICY_API_KEY). Each request is logged on stderr. Ctrl-C stops it.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("serve", help="serve a checkpoint over openpi's websocket policy protocol",
                              description=SERVE_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", help="a `fgeqa train` output folder (or its checkpoints/step-N)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: loopback only)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 picks a free one)")
    p.add_argument("--api-key-env", metavar="VAR", help="require the API key held in environment variable VAR")
    p.add_argument("--max-message-mb", type=float, default=8.0,
                   help="refuse messages larger than this (default 8 MB; a 224x224 observation is 0.3 MB)")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--quiet", action="store_true", help="log only warnings, not each request")
    p.set_defaults(func=run_serve)


def api_key_from_env(var: str | None) -> str | None:
    import os

    from pipeline.errors import UserError
    if not var:
        return None
    key = os.environ.get(var)
    if not key:
        raise UserError(f"--api-key-env: environment variable {var} is not set or empty")
    return key


def run_serve(args) -> int:
    from pathlib import Path

    from pipeline.errors import UserError
    from train.checkpoint import TrainError

    from .compact import checkpoint_served
    from .server import PolicyServer, missing_dependency, serve_until_interrupted, setup_logging

    missing = missing_dependency()
    if missing:
        raise UserError(missing)
    key = api_key_from_env(args.api_key_env)
    if args.max_message_mb <= 0:
        raise UserError("--max-message-mb: must be positive")
    if args.threads < 1:
        raise UserError(f"--threads: must be at least 1, got {args.threads}")
    if not Path(args.checkpoint).is_dir():
        raise UserError(f"{args.checkpoint}: not a checkpoint folder")
    import torch
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise UserError(f"--device: {args.device} requested but CUDA is not available")
    torch.set_num_threads(args.threads)
    try:
        served = checkpoint_served(args.checkpoint, args.device)
    except TrainError as e:
        raise UserError(f"{args.checkpoint}: {e}") from None
    setup_logging(args.quiet)
    try:
        server = PolicyServer(served, args.host, args.port, api_key=key,
                              max_message_bytes=int(args.max_message_mb * 2 ** 20))
    except OSError as e:
        raise UserError(f"--host/--port: cannot bind {args.host}:{args.port} ({e.strerror or e})") from None
    return serve_until_interrupted(server, f"{served.name} ({Path(args.checkpoint)})")
