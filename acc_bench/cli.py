"""The ``acc-bench`` command line: one Typer app of thin commands that parse, call one stage and
print a summary.

The stage commands live in :mod:`acc_bench.cli_stages`, ``paper-figures`` and
``target-emulator`` in :mod:`acc_bench.cli_tools`, the shared options in
:mod:`acc_bench.cli_options`; this module makes the app and runs it.  Every command prints a
human table by default and one JSON object with ``--json``.  Errors are one line on stderr
(``acc-bench: error: ...``) and a non-zero exit status from :class:`~acc_bench.errors.ExitStatus`.
"""

from __future__ import annotations

import json
import sys

import typer

from . import cli_stages, cli_tools
from .cli_options import JsonOpt, ProtocolArg, RunArg, SetOpt, emit
from .errors import AbortedError, AccBenchError, ExitStatus

app = typer.Typer(
    name="acc-bench",
    help="System identification and experiment workbench for active vibration isolation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
protocol_app = typer.Typer(help="Protocol files.", no_args_is_help=True)
app.add_typer(protocol_app, name="protocol")

for _command in (cli_stages.identify, cli_stages.frf, cli_stages.fit, cli_stages.noise, cli_stages.sweep,
                 cli_stages.synthesize, cli_stages.evaluate):
    app.command()(_command)
app.command("paper-figures")(cli_tools.paper_figures)
app.command("target-emulator")(cli_tools.target_emulator)


@protocol_app.command("check")
def protocol_check(path: ProtocolArg, set_: SetOpt = None, as_json: JsonOpt = False) -> None:
    """Validate a protocol file without running anything."""
    from . import protocol as P

    lp = P.load(path, overrides=set_ or ())
    p = lp.protocol
    obj = {"ok": True, "file": str(path), "name": p.name, "sha256": lp.sha256,
           "resolved": json.loads(lp.resolved_json())}
    emit(obj, as_json, f"{path}: ok ({p.name}, fs = {p.bench.fs_hz:g} Hz, daq = {p.bench.daq})")


@app.command()
def inspect(run: RunArg, as_json: JsonOpt = False) -> None:
    """Show what a run file holds: provenance, stages, datasets with units, the log."""
    from .store import runfile as rf

    s = rf.summary(run)
    a = s["attrs"]
    lines = [f"{run}  (schema {a.get('schema')} v{a.get('schema_version')}, acc-bench {a.get('acc_bench_version')}, "
             f"backend {a.get('backend')}, created {a.get('created_utc')})"]
    for name, info in s["groups"].items():
        if "status" in info:
            lines.append(f"  /{name:<40} status={info['status']}")
        else:
            lines.append(f"  /{name:<40} {str(tuple(info['shape'])):>14} {info['dtype']:<10} [{info['units']}]")
    if s["log"]:
        lines.append("log:")
        lines.extend(f"  {x}" for x in s["log"])
    emit(s, as_json, "\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (errors as one line on stderr)."""
    from typer.exceptions import TyperException

    try:
        app(args=argv, standalone_mode=False, prog_name="acc-bench")
    except AbortedError as exc:
        typer.echo(f"acc-bench: aborted: {exc}", err=True)
        return int(ExitStatus.ABORTED)
    except AccBenchError as exc:
        msg = " ".join(str(exc).split("\n"))
        typer.echo(f"acc-bench: error: {msg}", err=True)
        return int(exc.exit_status)
    except typer.Abort:
        typer.echo("acc-bench: aborted", err=True)
        return int(ExitStatus.ABORTED)
    except typer.Exit as exc:
        return int(exc.exit_code)
    except TyperException as exc:  # usage errors: typer's own message and code
        show = getattr(exc, "show", None)
        if show is not None:
            show()
        else:
            typer.echo(f"acc-bench: error: {exc}", err=True)
        return int(getattr(exc, "exit_code", ExitStatus.USAGE))
    except KeyboardInterrupt:
        typer.echo("acc-bench: aborted by Ctrl-C", err=True)
        return int(ExitStatus.ABORTED)
    except OSError as exc:  # a file or device the command cannot use (AccBenchError's are above)
        typer.echo(f"acc-bench: error: {exc}", err=True)
        return int(ExitStatus.HARDWARE)
    return 0


if __name__ == "__main__":  # python -m acc_bench.cli
    sys.exit(main())
