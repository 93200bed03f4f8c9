"""Joint training (DESIGN §1 items 2-7): the per-batch joint step, the monodepth2 baseline, three
optimisers, DDP, periodic mask refresh through ordinary cache entries, and exact resume.

``jdof_pipe.train.loop.train(ctx, writer)`` is what the ``train`` stage runs; the other modules
hold one concept each (config, optim, batch, nets, step, baseline, ddp, rng, state, checkpointing,
reader, refresh, refresh_plan, epoch, metrics_log, plots, outputs, evaluate, malloc).
"""
