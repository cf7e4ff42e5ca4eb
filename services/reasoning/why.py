"""`hang why "<triple>"`: ask the running reasoner which rule and facts a belief came from."""

from __future__ import annotations

from dataclasses import replace

from hanging import keys
from hanging.bus import RequestError, Runtime, open_session
from hanging.cli_args import bus_config_from_args
from hanging.schema import WhyQuery, WhyReply


def main(args) -> int:
    cfg = replace(bus_config_from_args(args), mode="client", listen=())
    with open_session(cfg) as session:
        rt = Runtime(session, cfg.robot, "cli")
        try:
            reply = rt.request(keys.why(cfg.robot), WhyQuery(args.triple), WhyReply, timeout_s=10)
        except RequestError as exc:
            print(f"no explanation: {exc}")
            return 1
    print(f"(reasoner iteration {reply.iteration})")
    print(reply.text)
    return 0
