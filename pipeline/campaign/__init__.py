"""Campaigns: from a YAML file to the tasks it asks for.

- :mod:`~pipeline.campaign.params`: the parameter table (default, units, validator, source);
- :mod:`~pipeline.campaign.schema`: which parameters each registered scene accepts;
- :mod:`~pipeline.campaign.safe_yaml`, :mod:`~pipeline.campaign.files`: bounded reading,
  bare names resolved in ``campaigns/``;
- :mod:`~pipeline.campaign.validation`, :mod:`~pipeline.campaign.validators`,
  :mod:`~pipeline.campaign.grid`, :mod:`~pipeline.campaign.checks`,
  :mod:`~pipeline.campaign.limits`: everything refused before a task runs;
- :mod:`~pipeline.campaign.expand`, :mod:`~pipeline.campaign.keys`: the grid as tasks, each
  keyed by the hash of its parameters.
"""
from pipeline.campaign.document import Campaign
from pipeline.campaign.expand import Task, expand
from pipeline.campaign.files import load_campaign, parse_campaign, resolve_path
from pipeline.campaign.params import PARAMS, ParamSpec
from pipeline.campaign.schema import defaults, scene_names, scene_params, schema_table
from pipeline.campaign.validation import validate

__all__ = ["Campaign", "Task", "expand", "load_campaign", "parse_campaign", "resolve_path",
           "PARAMS", "ParamSpec", "defaults", "scene_names", "scene_params", "schema_table",
           "validate"]
