"""README's "Your own controller" shows examples/external_pi_controller.py in full, as the file is."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "external_pi_controller.py"


def test_readme_shows_the_external_controller_verbatim_and_it_is_short() -> None:
    section = (REPO / "README.md").read_text(encoding="utf-8").split("### Your own controller\n", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    example = EXAMPLE.read_text(encoding="utf-8")
    assert code == example
    assert len(example.splitlines()) <= 40
    assert "import surge_sil" not in example and "from surge_sil" not in example  # plain rclpy
