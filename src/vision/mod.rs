//! Camera model, ground features and homography visual odometry. (Being written.)
