"""The paper's simulation studies of trained policies (Section V-A to V-D).

    python -m np_throw.study performance    --checkpoint CKPT --out DIR [--num-configs 4096] [--seeds 0,1,2]
    python -m np_throw.study generalization --checkpoint CKPT --out DIR
    python -m np_throw.study sensitivity    --checkpoint CKPT --out DIR
    python -m np_throw.study uncertainty    --checkpoint CKPT --checkpoint CKPT2 ... --out DIR

Each writes ``DIR/<name>.csv`` (its rows: a generalization cell, a performance or sensitivity
bin, an uncertainty policy and noise level, each with its episodes and success rate),
``DIR/<name>.png`` (the paper's kind of figure), ``DIR/<name>.md`` (the table, beside the paper's
numbers where it gives them) and ``DIR/<name>.json`` (the summary and the wall time). Every
episode is one deterministic rollout of ``np_throw.rollout.run_episodes``, as ``evaluate`` runs
them, thousands per batched env.
"""
