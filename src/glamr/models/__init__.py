"""Networks: the generative motion infiller and the global trajectory predictor (shared CVAE scaffolding).

- :mod:`.components`: transformer stack, query transformer, time encoding, MLP, BiLSTM.
- :mod:`.cvae`: diagonal Gaussians, Gaussian heads, KL, the CVAE base class.
- :mod:`.infiller`: ``InfillerNet``, ``InfillerModule``, ``infill(...)``.
- :mod:`.traj_pred`: ``TrajPredNet``, ``TrajPredModule``, ``predict_trajectory(...)``.
- :mod:`.pipeline`: ``infill_and_predict(...)``.
- :mod:`.baselines`, :mod:`.metrics`: slerp / hold / standing / straight baselines, PA-MPJPE, root errors.
"""
