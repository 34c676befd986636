"""One license for the repository: the LICENSE file is the Apache License 2.0 text, and every package declares that
license in its ``package.xml`` and its ``setup.py`` (as the README says)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_license_file_is_apache_2_and_every_package_declares_it() -> None:
    text = (ROOT / "LICENSE").read_text()
    assert text.split()[:4] == ["Apache", "License", "Version", "2.0,"], text[:80]
    for part in ("TERMS AND CONDITIONS FOR USE, REPRODUCTION, AND DISTRIBUTION", "END OF TERMS AND CONDITIONS"):
        assert part in text, part
    packages = sorted(p.parent for p in (ROOT / "src").glob("*/package.xml"))
    assert len(packages) == 5, packages
    for pkg in packages:
        licenses = [e.text for e in ET.parse(pkg / "package.xml").getroot().findall("license")]
        assert licenses == ["Apache-2.0"], (pkg.name, licenses)
        assert re.findall(r'license="([^"]+)"', (pkg / "setup.py").read_text()) == ["Apache-2.0"], pkg.name
    assert "[`LICENSE`](LICENSE)" in (ROOT / "README.md").read_text()
