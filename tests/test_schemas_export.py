"""The exported JSON schemas are current, and the schemas package never imports zenoh."""

from __future__ import annotations

import json
import subprocess
import sys

from schemas_helpers import TYPES

from stare.schemas import export
from stare.schemas.messages import MESSAGE_TYPES, StepTracks

# --- exported JSON schemas and the import boundary --------------------------------------


def test_checked_in_json_schemas_are_current():
    stale = export.stale_files()
    assert not stale, f"stale JSON schemas {stale}: run `python -m stare.schemas.export`"


@TYPES
def test_json_schema_lists_every_field(type_):
    schema = json.loads(export.render(type_))
    definition = schema["$defs"][type_.__name__]
    assert set(definition["properties"]) == set(type_.__struct_fields__)
    assert definition["additionalProperties"] is False


def test_export_check_and_write(tmp_path, capsys):
    assert export.main(["--check", "--dir", str(tmp_path)]) == 1
    assert "stale" in capsys.readouterr().err
    (tmp_path / "Removed.json").write_text("{}\n")
    assert export.main(["--dir", str(tmp_path)]) == 0
    assert not (tmp_path / "Removed.json").exists()
    assert export.main(["--check", "--dir", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(f"{t.__name__}.json" for t in MESSAGE_TYPES)
    text = (tmp_path / "StepTracks.json").read_text()
    assert text.endswith("}\n") and text == export.render(StepTracks)


def test_schemas_does_not_import_zenoh():
    code = "import sys, stare.schemas, stare.schemas.export; sys.exit('zenoh' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0

