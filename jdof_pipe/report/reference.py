"""The paper's published figures (DESIGN §1), shown as reference rows in the report's tables.

They are KITTI numbers (Eigen split without pretraining; KITTI Flow 2015 training set): a run on
the synthetic world is not comparable to them, only laid out the same way.
"""

PAPER_DEPTH = {"abs_rel": 0.095, "sq_rel": 0.618, "rmse": 3.940, "rmse_log": 0.168,
               "a1": 0.904, "a2": 0.969, "a3": 0.988}
PAPER_FLOW = {"epe": 2.43, "fl_all": 15.63}
PAPER_LABEL = "paper (KITTI, reference)"
