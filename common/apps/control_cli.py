"""``footstep pause | resume | stop [--emergency] | cancel ID``: the operator's buttons, one request each."""
from __future__ import annotations

from typing import Annotated, Any

import typer

from common.apps.client_cli import Context, client_command


def _command(cx: Context, command: str) -> dict[str, Any]:
    reply = cx.client.request("step_control/command", {"command": command}, timeout=5.0)
    fb = reply.get("feedback", {})
    cx.say(f"{command.replace('_', ' ')}: step_control is {reply.get('state')}"
           f"{' (walk ' + str(fb.get('walk_id')) + ', last step performed ' + str(fb.get('last_performed')) + ')' if fb else ''}"
           f"{' - ' + fb['message'] if fb.get('message') else ''}")
    return reply


@client_command("pause")
def pause(cx: Context) -> dict[str, Any]:
    """Finish the step in flight, then hold the walk (PAUSED)."""
    return _command(cx, "pause")


@client_command("resume")
def resume(cx: Context) -> dict[str, Any]:
    """Continue a paused (or recovered) walk."""
    return _command(cx, "resume")


@client_command("stop")
def stop(cx: Context,
         emergency: Annotated[bool, typer.Option("--emergency", help="halt now: drop the step in flight (FAILED)")]
         = False) -> dict[str, Any]:
    """End the walk: finish the step in flight, then stop (FINISHED, stopped); --emergency halts at once."""
    return _command(cx, "emergency_stop" if emergency else "stop")


@client_command("cancel")
def cancel(cx: Context, request_id: Annotated[str, typer.Argument(metavar="ID", help="the plan request's id")]
           ) -> dict[str, Any]:
    """Cancel a running or queued plan request by its id (the planner replies CANCELLED to it)."""
    reply = cx.client.request("planner/cancel", {"id": request_id}, timeout=5.0)
    cx.say(f"cancelled {request_id} (it was {reply.get('was')})")
    return reply
