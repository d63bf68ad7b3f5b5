"""Re-make the excerpts of test/data/koroglu-running/*.mat from the full collection.

    python test/data/make_excerpts.py ../shared/data test/data

Each GDLBIO .mat is cut to its first 2400 samples (12 s at 200 Hz) and the foot-prints
inside them, keeping the variables the readers use (imu_data, timestamps, strideIndex, GCP_wcf,
GCP), saved compressed. The UMN excerpts are `head -n 1801` of each CSV (see PROVENANCE.md).
"""

import sys
from pathlib import Path

from scipy.io import loadmat, savemat

N_SAMPLES = 2400


def main(src: Path, dst: Path) -> None:
    for n in (30, 51, 53, 56, 60, 66):
        name = f'SensorConnectData_{n}_GDLBIO.mat'
        m = loadmat(src / 'koroglu-running' / name)
        keep = m['strideIndex'].ravel() < N_SAMPLES
        out = {'imu_data': m['imu_data'][:N_SAMPLES],
               'timestamps': m['timestamps'][:, :N_SAMPLES],
               'strideIndex': m['strideIndex'][:, keep], 'GCP_wcf': m['GCP_wcf'][keep],
               'GCP': m['GCP'][keep]}
        savemat(dst / 'koroglu-running' / name, out, do_compression=True)
        print(f'{name}: {int(keep.sum())} of {keep.size} foot-prints')


if __name__ == '__main__':
    main(Path(sys.argv[1]), Path(sys.argv[2]))
