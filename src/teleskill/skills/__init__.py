"""Hierarchical skill network (HSN): model, losses, training, checkpoints.

Public API (import from the modules; this package imports nothing heavy so ``teleskill --help`` stays fast):

* :class:`teleskill.skills.config.HSNConfig`, :class:`~teleskill.skills.config.TrainConfig`,
  :func:`~teleskill.skills.config.demo_config`
* :class:`teleskill.skills.hsn.HSN` (``encode_image``, ``prior``, ``prior_mc``, ``sample_dropout_masks``,
  ``posterior``, ``decode``, ``normalizer``)
* :func:`teleskill.skills.checkpoint.save_checkpoint`, :func:`~teleskill.skills.checkpoint.load_checkpoint`
* :func:`teleskill.skills.train.train` -> :class:`~teleskill.skills.train.TrainResult`
"""
