"""``python -m examples.kitti.synthetic``: :func:`examples.kitti.synthetic.main`."""

from examples.kitti.synthetic.generator import main

if __name__ == "__main__":
    main()
