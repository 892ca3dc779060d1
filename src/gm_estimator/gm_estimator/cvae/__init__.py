"""Motion cVAE prior (thesis 5.4, HuMoR-style): model, rollouts (the estimator's API), training, evaluation.

API: ``from gm_estimator.cvae.rollout import load_pretrained, rollout, encode_sequence, sample_prior, Rollout``.
Commands: ``gm-train-cvae``, ``gm-eval-cvae``, ``python -m gm_estimator.cvae.finetune_heads`` (re-train only the
contact / step-plane heads; decoded motion bit-identical). Shipped weights and model cards: ``cvae/weights/``.
"""
