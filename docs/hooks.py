"""MkDocs hooks: the home page is README.md, whose links point into docs/ from the repository root; the
output page shows the JSON schema from its one source, ``adaptive_rb.experiments.JSON_SCHEMA``."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
SCHEMA_MARKER = "<!-- JSON_SCHEMA -->"


def _json_schema() -> str:
    """``JSON_SCHEMA`` read from experiments.py's source (no import: the docs build needs no Pinocchio)."""
    tree = ast.parse((ROOT / "adaptive_rb" / "experiments.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "JSON_SCHEMA" for t in node.targets):
            return ast.literal_eval(node.value)
    raise ValueError("docs/hooks.py: adaptive_rb/experiments.py defines no JSON_SCHEMA")


def on_page_markdown(markdown, page, **kwargs):
    if page.file.src_uri == "index.md":
        return README.read_text(encoding="utf-8").replace("](docs/", "](")
    if SCHEMA_MARKER in markdown:
        return markdown.replace(SCHEMA_MARKER, "```\n" + _json_schema().rstrip("\n") + "\n```")
    return markdown
