; ARIA robot parameters for the amigo, the lines beliefbot reads (from ARIA's params/amigo.p
; as listed in the workplace's reference/robots.md). Units: mm, degrees. AngleConvFactor is
; written as in ARIA's files, 0.001534 (2 pi / 4096); the reference's table rounds it to 0.00153.

[General settings]
Class            Pioneer
Subclass         amigo
RobotRadius      180.00000
RobotWidth       279.00000
RobotLength      330.00000
RobotLengthFront 160.00000
RobotLengthRear  170.00000
MaxRVelocity     300
MaxVelocity      1000
SwitchToBaudRate 38400
AngleConvFactor  0.001534   ; radians per angular unit (2PI/4096)
DistConvFactor   0.50830
VelConvFactor    0.61540
RangeConvFactor  1.00000
DiffConvFactor   0.01100
SonarNum         8

[Sonar]
; SonarUnit index x y heading
SonarUnit 0 76 100 90
SonarUnit 1 125 75 41
SonarUnit 2 150 30 15
SonarUnit 3 150 -30 -15
SonarUnit 4 125 -75 -41
SonarUnit 5 76 -100 -90
SonarUnit 6 -140 -58 -145
SonarUnit 7 -140 58 145
