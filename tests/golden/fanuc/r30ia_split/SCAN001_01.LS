/PROG  SCAN001_01
/ATTR
OWNER		= MNEDITOR;
COMMENT		= "golden 1/2";
PROG_SIZE	= 0;
CREATE		= DATE 26-12-16  TIME 09:30:00;
MODIFIED	= DATE 26-12-16  TIME 09:30:00;
FILE_NAME	= ;
VERSION		= 0;
LINE_COUNT	= 15;
MEMORY_SIZE	= 0;
PROTECT		= READ_WRITE;
TCD:  STACK_SIZE	= 0,
      TASK_PRIORITY	= 50,
      TIME_SLICE	= 0,
      BUSY_LAMP_OFF	= 0,
      ABORT_REQUEST	= 0,
      PAUSE_REQUEST	= 0;
DEFAULT_GROUP	= 1,*,*,*,*;
CONTROL_CODE	= 00000000 00000000;
/MN
   1:  !allscan_sim golden ;
   2:  !UT beam X0 Y0 Z793.6mm ;
   3:  UFRAME_NUM=0 ;
   4:  UTOOL_NUM=1 ;
   5:J P[1] 100% FINE ;
   6:J P[2] 100% FINE ;
   7:J P[3] 100% FINE ;
   8:  !pass 1 of 2 ;
   9:  DO[1]=ON ;
  10:L P[4] 100mm/sec CNT100 ;
  11:L P[5] 100mm/sec CNT100 ;
  12:L P[6] 100mm/sec CNT100 ;
  13:L P[7] 100mm/sec CNT100 ;
  14:L P[8] 100mm/sec FINE ;
  15:  DO[1]=OFF ;
/POS
P[1]{
   GP1:
	UF : 0, UT : 1,	
	J1=     0.000000 deg,	J2=     0.000000 deg,	J3=     0.000000 deg,
	J4=     0.000000 deg,	J5=   -90.000000 deg,	J6=     0.000000 deg
};
P[2]{
   GP1:
	UF : 0, UT : 1,	
	J1=    10.000000 deg,	J2=     5.000000 deg,	J3=    -3.000000 deg,
	J4=     0.000000 deg,	J5=   -85.000000 deg,	J6=     0.000000 deg
};
P[3]{
   GP1:
	UF : 0, UT : 1,	
	J1=    10.000000 deg,	J2=     5.000000 deg,	J3=    -3.000000 deg,
	J4=     0.000000 deg,	J5=   -80.000000 deg,	J6=     0.000000 deg
};
P[4]{
   GP1:
	UF : 0, UT : 1,	
	J1=    11.600000 deg,	J2=     5.200000 deg,	J3=    -3.100000 deg,
	J4=     0.000000 deg,	J5=   -80.200000 deg,	J6=     0.800000 deg
};
P[5]{
   GP1:
	UF : 0, UT : 1,	
	J1=    13.200000 deg,	J2=     5.400000 deg,	J3=    -3.200000 deg,
	J4=     0.000000 deg,	J5=   -80.400000 deg,	J6=     1.600000 deg
};
P[6]{
   GP1:
	UF : 0, UT : 1,	
	J1=    14.800000 deg,	J2=     5.600000 deg,	J3=    -3.300000 deg,
	J4=     0.000000 deg,	J5=   -80.600000 deg,	J6=     2.400000 deg
};
P[7]{
   GP1:
	UF : 0, UT : 1,	
	J1=    16.400000 deg,	J2=     5.800000 deg,	J3=    -3.400000 deg,
	J4=     0.000000 deg,	J5=   -80.800000 deg,	J6=     3.200000 deg
};
P[8]{
   GP1:
	UF : 0, UT : 1,	
	J1=    18.000000 deg,	J2=     6.000000 deg,	J3=    -3.500000 deg,
	J4=     0.000000 deg,	J5=   -81.000000 deg,	J6=     4.000000 deg
};
/END
