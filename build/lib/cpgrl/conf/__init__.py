"""The Hydra configs of the recipes, packaged as cpgrl.conf (config_path pkg://cpgrl.conf)."""
