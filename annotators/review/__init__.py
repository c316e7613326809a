"""Expert review in the terminal: ``fgeqa review endpoints|qa|episodes|status``.

The paper's endpoints were kept by a panel of UAV experts, its QA passed a human validation round
and its episodes a final manual replay. This package is that human step:

- ``log``: the append-only decision logs ``RUN/reviews/<kind>.jsonl`` and their aggregation across
  reviewers by quorum (``aggregate`` is what ``pipeline.decisions`` reads);
- ``agreement``: progress and inter-reviewer agreement (Fleiss' kappa);
- ``items``: what there is to review in a run folder;
- ``termimage``, ``screen``: images and screens drawn in the terminal;
- ``endpoints``, ``qa``, ``episodes``: the three review screens;
- ``batch``: CSV import and export; ``commands``: the command line.
"""
