"""Expression decomposition (HOSVD), strength, recognition, copied expressions and regions, and their evaluation."""
