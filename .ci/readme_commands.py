"""Print the README's set-up commands, one per line: the ``bash`` code blocks of its first
section whose heading starts with "Set-up" (used by ``.ci/run``)."""
import re
import sys

text = open(sys.argv[1], encoding="utf-8").read()
section = re.search(r"^## Set-up[^\n]*\n(.*?)(?=^## )", text, flags=re.S | re.M)
if section is None:
    sys.exit("README: no '## Set-up' section")
for block in re.findall(r"```bash\n(.*?)```", section.group(1), flags=re.S):
    lines = [ln for ln in block.strip().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    print(" && ".join(lines))
