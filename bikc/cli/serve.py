"""Serve a trained run's policy over HTTP (observation -> action), or drive sim episodes through a server.

Examples:
  python tools/serve.py --run runs/transfer_cube/bikc_plus/A                     # http://127.0.0.1:8765
  python tools/serve.py --run runs/transfer_cube/bikc_plus/A --host 0.0.0.0 --port 8765 evaluate.eps=0.2
  python tools/serve.py --client http://127.0.0.1:8765 --episodes 5               # sim episodes through it

The protocol (GET /info, POST /reset, POST /act with .npz bodies) is described in bikc/serve.py and the
README ("Deployment: the policy server").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from bikc.cli.common import console_script, setup_logging


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog="\n".join(__doc__.splitlines()[1:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, help="the run folder whose policy to serve")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (0.0.0.0: every interface)")
    p.add_argument("--port", type=int, default=8765, help="port (0: any free one; the chosen one is printed)")
    p.add_argument("--client", metavar="URL", help="instead of serving: roll out sim episodes through the server at URL")
    p.add_argument("--episodes", type=int, default=1, help="with --client: episodes (evaluation seeds from 1e9)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="with --run: config overrides (evaluate.eps=0.2, ...)")
    args = p.parse_intermixed_args()
    setup_logging()
    from bikc.errors import BikcError

    if args.client:
        from bikc.data.record import eval_seeds
        from bikc.envs.runner import RolloutSpec, evaluate
        from bikc.serve import RemotePolicy

        remote = RemotePolicy(args.client)
        info = remote.info
        task = {"name": info["task"], "cameras": info["cameras"], **({"resolution": info["resolution"]} if info["cameras"] else {})}
        res = evaluate(remote, RolloutSpec(task=task, seeds=eval_seeds(args.episodes), workers=1, batch_size=1))
        for e in res["episodes"]:
            print(json.dumps({"seed": e["seed"], "reached": e["reached"], "success": e["success"], "steps": e["steps"]}))
        s = res["summary"]
        print(f"{sum(e['success'] for e in res['episodes'])}/{len(res['episodes'])} successful through {args.client}; "
              f"{s['policy_calls']} requests, round trip {s['latency_p50_ms']:.2f} ms median (observation out, action back)")
        return 0
    if args.run is None:
        raise BikcError("give --run RUN to serve, or --client URL to drive sim episodes through a server")
    from bikc.serve import PolicyService, make_server

    service = PolicyService(args.run, args.overrides)
    server = make_server(service, args.host, args.port)
    host, port = server.server_address[:2]
    print(f"serving {service.info['method']} ({args.run}) on http://{host}:{port}  "
          f"cameras {service.info['cameras']}, object state {service.info['object_state']}", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


cli = console_script(main)


if __name__ == "__main__":
    cli()
