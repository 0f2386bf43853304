"""Research on shapeform, kept outside the installed package (studies/README.md).

Each study is a module run from the repository root (``python -m studies.e4``,
``python -m studies.rigidity rigid|topology|page``; ``make study-e4``, ``make
study-rigidity``) that writes its page under docs/. The studies use shapeform's public
API (``shapeform.api``, ``shapeform.formation``, the scenario contract) and nothing of the
processes or the CLI; the wheel and the image hold none of this folder.
"""

__all__: list[str] = []
