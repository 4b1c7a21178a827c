"""Campaign files shipped with the harness: ``nightly.toml`` (a firmware team's nightly matrix, docs/campaigns.md).

``hil campaign $(python -c "import hil.campaign.examples as e; print(e.NIGHTLY)") --plan`` prints its cells.
"""

from importlib import resources
from pathlib import Path

#: the complete example campaign file
NIGHTLY = Path(str(resources.files(__name__) / "nightly.toml"))
