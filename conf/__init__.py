"""The Hydra configs of the recipes, packaged as cpgrl.conf (config_path pkg://cpgrl.conf).

Importing it registers the typed schemas and the learner's part options (``algo/update``,
``algo/exploration``) in Hydra's ConfigStore, so Hydra's compose API finds them as the
recipes do."""

from cpgrl.config import register_configs

register_configs()
