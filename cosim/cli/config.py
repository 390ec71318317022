"""``cosim config schema``: the JSON Schema of a config file, for editors (YAML language servers, IDEs)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from cosim.console import fail
from cosim.errors import PROJECT_ERRORS

config_app = typer.Typer(no_args_is_help=True, help="Config files: their JSON Schema.")

KINDS = ("scenario", "hil", "campaign")


@config_app.command("schema")
def schema_command(
    kind: str = typer.Argument("scenario", help=f"Which file: {', '.join(KINDS)}."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the schema to this file (default: print it)."),
) -> None:
    """Print (or write) the JSON Schema of a scenario, HIL or campaign file.

    Point an editor at it, e.g. a `# yaml-language-server: $schema=scenario.schema.json`
    first line in a scenario file.
    """
    # (the models are imported here: cosim --help would otherwise import CasADi for them)
    from cosim.campaign.spec import CampaignSpec
    from cosim.config.hil import HilConfig
    from cosim.config.scenario import ScenarioConfig
    from cosim.results.files import check_writable_file, write_text_atomic

    models = {"scenario": ScenarioConfig, "hil": HilConfig, "campaign": CampaignSpec}
    try:
        if kind not in models:
            raise typer.BadParameter(f"{kind!r}; one of {', '.join(KINDS)}", param_hint="KIND")
        text = json.dumps(models[kind].model_json_schema(), indent=2, sort_keys=True) + "\n"
        if out is None:
            typer.echo(text, nl=False)
        else:
            write_text_atomic(check_writable_file(out), text)
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
